// What the host stub records and lets a test set (stub.cpp, stub_main.cpp).
#ifndef FLAPLAB_STUB_STATE_H
#define FLAPLAB_STUB_STATE_H

#include <stddef.h>
#include <stdint.h>

#include <vector>

#include "Arduino.h"
#include "SPI.h"

struct StubState {
  uint8_t pin[64] = {};
  unsigned long millis = 0;
  uint32_t primask = 0;
  bool irq_enabled = false;
  std::vector<uint8_t> rx;
  size_t rx_pos = 0;
  std::vector<uint8_t> tx;
  std::vector<size_t> writes;  // size of every SerialUSB.write
  int usb_room = 64;           // what availableForWrite() answers
  uint32_t spi_clock = 0;
  uint8_t spi_mode = 0xFF;
  uint16_t spi_last_command = 0;
  uint16_t encoder_angle14 = 0;
  uint16_t encoder_diag = 0x0180;  // DIAAGC: LF (offset compensation done), AGC 0x80
  bool encoder_error_flag = false;
  bool encoder_bad_parity = false;
  uint32_t irq_priority[32] = {};  // NVIC_SetPriority by IRQ number
  uint32_t irq_enabled_mask = 0;
  bool usb_refuses = false;  // SerialUSB.write answers (size_t)-1, as the SAMD core does
                             // when USB is not configured or its send timed out
};
extern StubState g_stub;

#endif  // FLAPLAB_STUB_STATE_H
