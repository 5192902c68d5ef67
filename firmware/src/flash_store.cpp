#include "flash_store.h"

#include "arduino_api.h"
#include <string.h>

namespace mechaduino {

namespace {
constexpr size_t kRowBytes = 256;
constexpr size_t kPageBytes = 64;

// Reserved in flash, erased state. Read through a volatile pointer: NVMCTRL changes it.
#ifdef FLAPLAB_HOST_STUB
// The host stub build (firmware/test/arduino_stub) has no NVMCTRL: the area is plain memory.
__attribute__((aligned(kRowBytes))) uint8_t kArea[kFlashStoreBytes] = {0xFF};
#else
__attribute__((aligned(kRowBytes), used)) const uint8_t kArea[kFlashStoreBytes] = {0xFF};
#endif

void nvm_wait() {
  while (!NVMCTRL->INTFLAG.bit.READY) {
  }
}

void nvm_command(uint32_t cmd, uintptr_t addr) {
  NVMCTRL->ADDR.reg = static_cast<uint32_t>(addr / 2);  // the address register counts 16-bit words
  NVMCTRL->CTRLA.reg = static_cast<uint16_t>(NVMCTRL_CTRLA_CMDEX_KEY | cmd);
  nvm_wait();
}
}  // namespace

void flash_store_read(uint8_t* out, size_t n) {
  const volatile uint8_t* src = kArea;  // volatile: the compiler must not fold the initialiser in
  for (size_t i = 0; i < n && i < kFlashStoreBytes; ++i) out[i] = src[i];
}

bool flash_store_write(const uint8_t* data, size_t n) {
  if (n > kFlashStoreBytes) return false;
  const uintptr_t base = reinterpret_cast<uintptr_t>(kArea);
  NVMCTRL->CTRLB.bit.MANW = 1;  // pages are written by command, not when the buffer fills
  for (size_t row = 0; row < kFlashStoreBytes; row += kRowBytes)
    nvm_command(NVMCTRL_CTRLA_CMD_ER, base + row);
  for (size_t page = 0; page < n; page += kPageBytes) {
    nvm_command(NVMCTRL_CTRLA_CMD_PBC, base + page);
    uint32_t words[kPageBytes / 4];
    memset(words, 0xFF, sizeof words);
    memcpy(words, data + page, n - page < kPageBytes ? n - page : kPageBytes);
    volatile uint32_t* dst = reinterpret_cast<volatile uint32_t*>(base + page);
    for (size_t i = 0; i < kPageBytes / 4; ++i) dst[i] = words[i];  // fills the page buffer
    nvm_command(NVMCTRL_CTRLA_CMD_WP, base + page);
  }
  return true;
}

}  // namespace mechaduino
