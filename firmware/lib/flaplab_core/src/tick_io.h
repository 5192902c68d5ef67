// What the control tick reads and drives on a board: the q1 angle in, the q1 effort and the q2
// command out. Tick context only (the board's fixed-rate timer interrupt on the Mechaduino).
#ifndef FLAPLAB_TICK_IO_H
#define FLAPLAB_TICK_IO_H

#include <stdint.h>

namespace flaplab {

class TickIo {
 public:
  // q1 angle, rad q16, continuous (not wrapped at +-pi), 0 = wing hanging. Returns false if this
  // tick's sensor frame was bad (parity / error flag): *q1_q16 then holds the last good value.
  virtual bool read_q1(int32_t* q1_q16) = 0;
  // q1 effort, signed driver counts q8 (already saturated by the core); 0 cuts the current.
  virtual void write_q1_effort(int32_t u_q8) = 0;
  // q2 servo command, rad q16 (already rate-limited and inside the q2 limit).
  virtual void write_q2_angle(int32_t q2_q16) = 0;

 protected:
  ~TickIo() = default;
};

}  // namespace flaplab

#endif  // FLAPLAB_TICK_IO_H
