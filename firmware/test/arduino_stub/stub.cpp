// Definitions behind the Arduino/SPI/CMSIS host stub: plain memory and recorders that
// stub_main.cpp inspects.
#include "stub.h"

#include <string.h>

StubState g_stub;

static Port g_port;
static Gclk g_gclk;
static Tc g_tc3, g_tc5;
static Tcc g_tcc0, g_tcc1;
static Nvmctrl g_nvmctrl;
static const bool g_nvm_ready = [] {
  g_nvmctrl.INTFLAG.reg = 1;  // READY: commands complete at once on the stub
  return true;
}();
Port* const PORT = &g_port;
Gclk* const GCLK = &g_gclk;
Tc* const TC3 = &g_tc3;
Tc* const TC5 = &g_tc5;
Tcc* const TCC0 = &g_tcc0;
Tcc* const TCC1 = &g_tcc1;
Nvmctrl* const NVMCTRL = &g_nvmctrl;

void NVIC_EnableIRQ(IRQn_Type n) {
  g_stub.irq_enabled = true;
  g_stub.irq_enabled_mask |= 1u << n;
}
void NVIC_SetPriority(IRQn_Type n, uint32_t p) {
  g_stub.irq_priority[n] = p;
}
uint32_t __get_PRIMASK(void) {
  return g_stub.primask;
}
void __set_PRIMASK(uint32_t m) {
  g_stub.primask = m;
}
void __disable_irq(void) {
  g_stub.primask = 1;
}
void __enable_irq(void) {
  g_stub.primask = 0;
}

void pinMode(uint32_t, uint32_t) {}
void digitalWrite(uint32_t pin, uint32_t val) {
  if (pin < 64) g_stub.pin[pin] = static_cast<uint8_t>(val);
}
int digitalRead(uint32_t pin) {
  return pin < 64 ? g_stub.pin[pin] : 0;
}
unsigned long millis(void) {
  return g_stub.millis;
}
unsigned long micros(void) {
  return g_stub.millis * 1000ul;
}
void delay(unsigned long ms) {
  g_stub.millis += ms;
}

Serial_ SerialUSB;
void Serial_::begin(uint32_t) {}
int Serial_::available(void) {
  return static_cast<int>(g_stub.rx.size() - g_stub.rx_pos);
}
int Serial_::availableForWrite(void) {
  return g_stub.usb_room;
}
int Serial_::read(void) {
  if (g_stub.rx_pos >= g_stub.rx.size()) return -1;
  return g_stub.rx[g_stub.rx_pos++];
}
size_t Serial_::write(const uint8_t* buffer, size_t size) {
  if (g_stub.usb_refuses) return static_cast<size_t>(-1);
  g_stub.writes.push_back(size);
  g_stub.tx.insert(g_stub.tx.end(), buffer, buffer + size);
  return size;
}
Serial_::operator bool() {
  return true;
}

SPIClass SPI;
void SPIClass::begin() {}
void SPIClass::beginTransaction(SPISettings s) {
  g_stub.spi_clock = s.clock_;
  g_stub.spi_mode = s.data_mode_;
}
void SPIClass::endTransaction(void) {}
// The AS5047D's pipeline: each frame answers the previous frame's command (the register read
// now: ANGLECOM 0x3FFF = the angle, DIAAGC 0x3FFC = the diagnostics; anything else 0).
uint16_t SPIClass::transfer16(uint16_t data) {
  const uint16_t asked = static_cast<uint16_t>(g_stub.spi_last_command & 0x3FFFu);
  g_stub.spi_last_command = data;
  uint16_t f = 0;
  if (asked == 0x3FFFu) f = static_cast<uint16_t>(g_stub.encoder_angle14 & 0x3FFFu);
  if (asked == 0x3FFCu) f = static_cast<uint16_t>(g_stub.encoder_diag & 0x3FFFu);
  if (g_stub.encoder_error_flag) f |= 0x4000u;
  if (__builtin_popcount(f) & 1) f |= 0x8000u;  // even parity
  if (g_stub.encoder_bad_parity) f ^= 0x8000u;
  return f;
}
