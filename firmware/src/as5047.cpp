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
  uint16_t dummy;
  read(&dummy);  // primes the pipeline: the first answer belongs to no command of ours
  errors_ = 0;
}

bool As5047::read(uint16_t* angle_u16) {
  PORT->Group[1].OUTCLR.reg = kBitEncoderCs;  // direct port write: digitalWrite costs ~1 us
  const uint16_t frame = SPI.transfer16(kReadAngleCom);
  PORT->Group[1].OUTSET.reg = kBitEncoderCs;
  if (!frame_ok(frame)) {
    ++errors_;
    *angle_u16 = last_good_u16_;
    return false;
  }
  last_good_u16_ = static_cast<uint16_t>((frame & 0x3FFFu) << 2);
  *angle_u16 = last_good_u16_;
  return true;
}

}  // namespace mechaduino
