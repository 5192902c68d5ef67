// A board's stepper calibration (the Mechaduino has one; the SIL and most fakes do not): the
// run that measures the encoder table, and the stored table's export and import (SPEC.md 7).
#ifndef FLAPLAB_CALIBRATOR_H
#define FLAPLAB_CALIBRATOR_H

#include <stdint.h>

namespace flaplab {

// Result of a calibration run (CALIB_DONE fields).
struct CalibOutcome {
  uint8_t result;  // protocol enum calib_result
  uint16_t steps;
  float detail_value;  // worst step-size deviation, rad
};

class Calibrator {
 public:
  // A valid table is in use (HELLO flag; NO_CALIBRATION latched at boot otherwise).
  virtual bool calibration_valid() const = 0;
  // A calibrator that keeps a table but cannot run a calibration (the SIL): CALIB_RUN is
  // UNSUPPORTED, CALIB_READ / CALIB_WRITE work.
  virtual bool calib_run_supported() const { return true; }
  // Loop context, under lock: begin a run (the core is in CALIBRATING from now on). false: refused.
  virtual bool calib_begin() = 0;
  // Tick context while CALIBRATING (instead of the controller): the board drives the motor.
  // Returns true once the run has ended, with *out filled.
  virtual bool calib_tick(CalibOutcome* out) = 0;
  // Loop or tick context: stop the run, motor off.
  virtual void calib_abort() = 0;
  // Export of the stored table blob (layout: SPEC.md 7), loop context.
  virtual uint16_t calib_blob_size() const = 0;
  virtual bool calib_blob_read(uint8_t* out, uint16_t offset, uint16_t n) const = 0;
  // Import: the whole blob; validates and stores it. Returns -1 when stored, else the failed
  // validation rule (SPEC.md 7; calibration.h) and nothing is stored.
  virtual int calib_blob_write(const uint8_t* blob, uint16_t n) = 0;

 protected:
  ~Calibrator() = default;
};

}  // namespace flaplab

#endif  // FLAPLAB_CALIBRATOR_H
