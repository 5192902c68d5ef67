// AS5047D absolute encoder on SPI (mode 1, 16-bit frames, <= 8 MHz asked: the SAMD core's
// divider turns 10 MHz into 12 MHz). Every frame returns the answer to the previous command;
// we always send "read ANGLECOM" (0xFFFF), so each answer is the compensated angle.
// Frame check: bit 15 makes the 16-bit frame's parity even, bit 14 is the error flag.
#ifndef FLAPLAB_AS5047_H
#define FLAPLAB_AS5047_H

#include <stdint.h>

namespace mechaduino {

class As5047 {
 public:
  void begin();
  // Tick context. Reads one frame. Returns true and the angle in u16 turns (14-bit reading x 4)
  // for a good frame; false for a bad one (parity or error flag): *angle_u16 is then the last
  // good angle. Bad frames are counted.
  bool read(uint16_t* angle_u16);
  uint32_t errors() const { return errors_; }

  static constexpr uint16_t kReadAngleCom = 0xFFFF;  // read bit + address 0x3FFF + parity
  // true if frame passes the parity and error-flag checks (exposed for tests).
  static bool frame_ok(uint16_t frame) {
    return (__builtin_popcount(frame) & 1) == 0 && (frame & 0x4000u) == 0;
  }

 private:
  uint16_t last_good_u16_ = 0;
  uint32_t errors_ = 0;
};

}  // namespace mechaduino

#endif  // FLAPLAB_AS5047_H
