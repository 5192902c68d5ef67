// AS5047D absolute encoder on SPI (mode 1, 16-bit frames, <= 8 MHz asked: the SAMD core's
// divider turns 10 MHz into 12 MHz). Every frame returns the answer to the previous command
// (the register sampled when the answer's frame starts). Each read is two frames: the first
// sends "read DIAAGC" and gets the angle (ANGLECOM, asked by the previous read's second frame),
// the second sends "read ANGLECOM" (for the next read) and gets the diagnostics: a magnet too
// weak (MAGL) or too strong (MAGH) or a CORDIC overflow (COF) makes the reading bad, like a
// frame with a wrong parity (bit 15 makes each frame's parity even) or the error flag (bit 14).
#ifndef FLAPLAB_AS5047_H
#define FLAPLAB_AS5047_H

#include <stdint.h>

namespace mechaduino {

class As5047 {
 public:
  void begin();
  // Tick context. Reads the angle and the diagnostics (two frames). Returns true and the angle
  // in u16 turns (14-bit reading x 4) when both frames pass their checks and the magnet is
  // fine; false otherwise: *angle_u16 is then the last good angle. Bad reads are counted.
  bool read(uint16_t* angle_u16);
  uint32_t errors() const { return errors_; }
  uint16_t diagnostics() const { return diag_; }  // the last DIAAGC (14 bits)

  static constexpr uint16_t kReadAngleCom = 0xFFFF;  // read bit + address 0x3FFF + parity
  static constexpr uint16_t kReadDiaAgc = 0xFFFC;    // read bit + address 0x3FFC + parity
  static constexpr uint16_t kDiagMagLow = 1u << 11, kDiagMagHigh = 1u << 10, kDiagCof = 1u << 9;
  // true if frame passes the parity and error-flag checks (exposed for tests).
  static bool frame_ok(uint16_t frame) {
    return (__builtin_popcount(frame) & 1) == 0 && (frame & 0x4000u) == 0;
  }
  // true if a DIAAGC answer says the magnet and the CORDIC are fine.
  static bool diagnostics_ok(uint16_t diag) {
    return (diag & (kDiagMagLow | kDiagMagHigh | kDiagCof)) == 0;
  }

 private:
  uint16_t last_good_u16_ = 0;
  uint16_t diag_ = 0;
  uint32_t errors_ = 0;
};

}  // namespace mechaduino

#endif  // FLAPLAB_AS5047_H
