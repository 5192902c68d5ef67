// The one interface between the portable core and a board (Mechaduino, SIL, test fakes).
//
// Contexts: "tick" methods are called from Core::tick() (the board's fixed-rate timer interrupt
// on the Mechaduino); "loop" methods from Core::poll() (the Arduino loop()). The core never reads
// a clock: the tick count is its time, and the board tells it the true loop rate at construction.
#ifndef FLAPLAB_BOARD_H
#define FLAPLAB_BOARD_H

#include <stddef.h>
#include <stdint.h>

namespace flaplab {

// Result of a calibration run (CALIB_DONE fields).
struct CalibOutcome {
  uint8_t result;          // protocol enum calib_result
  uint16_t steps;
  float detail_value;      // worst step-size deviation, rad
};

class Board {
 public:
  // ---- tick context ----
  // q1 angle, rad q16, continuous (not wrapped at +-pi), 0 = wing hanging. Returns false if this
  // tick's sensor frame was bad (parity / error flag): *q1_q16 then holds the last good value.
  virtual bool read_q1(int32_t* q1_q16) = 0;
  // q1 effort, signed driver counts q8 (already saturated by the core); 0 cuts the current.
  virtual void write_q1_effort(int32_t u_q8) = 0;
  // q2 servo command, rad q16 (already rate-limited and inside the q2 limit).
  virtual void write_q2_angle(int32_t q2_q16) = 0;

  // ---- loop context ----
  // Bytes received from the host; returns the count copied (0 when none). Never blocks.
  virtual size_t serial_read(uint8_t* buf, size_t cap) = 0;
  // Hands bytes to the host link; returns how many were taken (possibly fewer, 0 when the link
  // is full or down), never more than n. Never blocks.
  virtual size_t serial_write(const uint8_t* buf, size_t n) = 0;
  // Critical section against the tick (interrupts off on the board; nothing on the SIL). Held
  // only for a few microseconds: a command's effect on the shared state, never a validation.
  virtual void lock() {}
  virtual void unlock() {}

  // ---- calibration (boards that have it; the SIL does not) ----
  virtual bool calibration_supported() const { return false; }
  virtual bool calibration_valid() const { return true; }
  // loop context, under lock: begin a run (the core is in CALIBRATING from now on). false: refused.
  virtual bool calib_begin() { return false; }
  // tick context while CALIBRATING (instead of the controller): the board drives the motor.
  // Returns true once the run has ended, with *out filled.
  virtual bool calib_tick(CalibOutcome* out) {
    out->result = 3;  // ABORTED
    out->steps = 0;
    out->detail_value = 0.0f;
    return true;
  }
  virtual void calib_abort() {}
  // Export/import of the stored table blob (layout: SPEC.md), loop context.
  virtual uint16_t calib_blob_size() const { return 0; }
  virtual bool calib_blob_read(uint8_t* out, uint16_t offset, uint16_t n) const {
    (void)out; (void)offset; (void)n;
    return false;
  }
  // The whole imported blob; validates and stores it. Returns -1 when stored, else the failed
  // validation rule (SPEC.md 7; calibration.h) and nothing is stored.
  virtual int calib_blob_write(const uint8_t* blob, uint16_t n) {
    (void)blob; (void)n;
    return 0;
  }

 protected:
  ~Board() = default;
};

}  // namespace flaplab

#endif  // FLAPLAB_BOARD_H
