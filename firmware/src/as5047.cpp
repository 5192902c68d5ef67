#include "as5047.h"

#include "arduino_api.h"
#include <SPI.h>

#include "pins.h"

namespace mechaduino {

void As5047::begin() {
  pinMode(kPinEncoderCs, OUTPUT);
  digitalWrite(kPinEncoderCs, HIGH);
  SPI.begin();
  // The encoder is the only SPI device: one transaction for the whole run.
  SPI.beginTransaction(SPISettings(8000000, MSBFIRST, SPI_MODE1));
  // Primes the pipeline: this frame's answer belongs to no command of ours; its command makes
  // the first read's first answer the angle.
  PORT->Group[1].OUTCLR.reg = kBitEncoderCs;
  SPI.transfer16(kReadAngleCom);
  PORT->Group[1].OUTSET.reg = kBitEncoderCs;
}

namespace {
// One byte on SERCOM4 (the SPI object's, set up by SPI.begin / beginTransaction): the register
// path of SPIClassSAMD::transfer without its calls, ~250 cycles less per tick (the tick's 50 %
// budget, issue 11 §3). The Arduino stub build has no SERCOM registers: it keeps transfer16.
#ifndef FLAPLAB_SPI_STUB_H
[[gnu::always_inline]] inline uint8_t byte_io(uint8_t out) {
  SERCOM4->SPI.DATA.reg = out;
  while (!(SERCOM4->SPI.INTFLAG.reg & SERCOM_SPI_INTFLAG_RXC)) {
  }
  return static_cast<uint8_t>(SERCOM4->SPI.DATA.reg);
}
#endif

[[gnu::always_inline]] inline uint16_t frame(uint16_t command) {
  PORT->Group[1].OUTCLR.reg = kBitEncoderCs;  // direct port write: digitalWrite costs ~1 us
#ifdef FLAPLAB_SPI_STUB_H
  const uint16_t answer = SPI.transfer16(command);
#else
  const uint8_t msb = byte_io(static_cast<uint8_t>(command >> 8));  // MSB first (SPI_MODE1)
  const uint8_t lsb = byte_io(static_cast<uint8_t>(command));
  const uint16_t answer = static_cast<uint16_t>((msb << 8) | lsb);
#endif
  PORT->Group[1].OUTSET.reg = kBitEncoderCs;  // CSn high between frames (the chip needs 350 ns)
  return answer;
}
}  // namespace

bool As5047::read(uint16_t* angle_u16) {
  const uint16_t angle = frame(kReadDiaAgc);
  const uint16_t diag = frame(kReadAngleCom);
  diag_ = static_cast<uint16_t>(diag & 0x3FFFu);
  if (!frame_ok(angle) || !frame_ok(diag) || !diagnostics_ok(diag_)) {
    ++errors_;
    *angle_u16 = last_good_u16_;
    return false;
  }
  last_good_u16_ = static_cast<uint16_t>((angle & 0x3FFFu) << 2);
  *angle_u16 = last_good_u16_;
  return true;
}

}  // namespace mechaduino
