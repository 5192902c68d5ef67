// Stepper calibration: the encoder -> rotor-angle table, its blob (SPEC.md section 7), its
// validation, the run-time lookup, and the calibration run as a tick-driven state machine.
//
// Table: points[i] = encoder angle (u16, 65536 = one turn = 14-bit reading x 4) at full step i,
// i = 0..N-1, N = steps_per_rev; direction = +1 if a positive step increases the reading.
// Lookup (tick context): an inverse table made once when a table is accepted (loop context),
// 1025 entries over the encoder turn, linearly interpolated: rotor angle (u16 turn, 0 = step 0)
// from a raw reading, no division, no search in the tick.
#ifndef FLAPLAB_CALIBRATION_H
#define FLAPLAB_CALIBRATION_H

#include <stddef.h>
#include <stdint.h>

namespace flaplab {

constexpr uint16_t kCalibMaxSteps = 400;
constexpr uint16_t kCalibBlobVersion = 1;
constexpr size_t kCalibHeaderBytes = 16;
constexpr size_t calib_blob_bytes(uint16_t steps) {
  return kCalibHeaderBytes + 2u * steps;
}

struct CalibTable {
  uint16_t steps_per_rev = 0;
  int8_t direction = 1;
  uint16_t points[kCalibMaxSteps] = {};
};

// Validation rules of SPEC.md 7 (the NACK detail_index): 0 magic, 1 blob_version,
// 2 steps_per_rev, 3 direction, 4 crc, 5 step sizes (each within +-20 % of 65536 / N);
// a board reports kCalibRuleStore when a valid table could not be written to flash.
constexpr int kCalibRuleStore = 6;
// Returns -1 and fills *out when valid.
int calib_parse_blob(const uint8_t* blob, size_t n, uint16_t expected_steps, CalibTable* out);
// Writes the blob of t (crc computed); returns its length, 0 if cap is too small.
size_t calib_write_blob(const CalibTable& t, uint8_t* out, size_t cap);
// Worst |step - 65536/N| of a table, rad.
float calib_worst_step_error_rad(const CalibTable& t);

// Encoder reading -> rotor angle, for the tick.
class CalibLookup {
 public:
  // Loop context. t must be valid.
  void build(const CalibTable& t);
  bool valid() const { return valid_; }
  // Rotor angle in u16 turns (0 = full step 0, increasing with positive steps) of a raw
  // encoder reading (u16 turns).
  uint16_t rotor_u16(uint16_t encoder_u16) const {
    const uint16_t d =
        static_cast<uint16_t>(direction_ * static_cast<int32_t>(encoder_u16 - origin_));
    const uint32_t i = d >> 6;
    const uint32_t frac = d & 63u;
    const uint16_t r0 = inverse_[i];
    const uint16_t span = static_cast<uint16_t>(inverse_[i + 1] - r0);  // mod one turn
    return static_cast<uint16_t>(r0 + ((span * frac) >> 6));
  }

 private:
  bool valid_ = false;
  int32_t direction_ = 1;
  uint16_t origin_ = 0;
  uint16_t inverse_[1025] = {};
};

// Tick-driven calibration run: hold each full step open loop, average the encoder, go on.
struct CalibCommand {
  uint32_t electrical_bam;  // electrical angle to hold (coil A ~ sin, coil B ~ cos)
  int32_t current_q8;       // coil current magnitude, driver counts q8
};

class CalibrationRun {
 public:
  struct Params {
    uint16_t steps_per_rev = 200;
    int32_t current_q8 = 38 << 8;  // ~0.33 A
    uint32_t settle_ticks = 325;   // 50 ms at 6.5 kHz: the rotor comes to rest on the step
    uint32_t samples = 10;         // readings averaged per step
  };
  void begin(const Params& p);
  // Tick context. One tick: the last encoder reading (u16 turns) and whether it was good.
  // Returns false while running, true once done. A run that measured every step is done with
  // measured() true and its table not yet checked: the check (a blob, its CRC and the import
  // rules, ~42,000 cycles with divisions) does not belong in the tick; finish() does it.
  bool tick(uint16_t encoder_u16, bool encoder_ok, CalibCommand* cmd);
  // Loop context, once measured(): validates the table by the rules of an imported one and
  // sets result() (OK or INVALID) and worst_step_error_rad(). Returns result().
  uint8_t finish();
  void abort() {
    done_ = true;
    measured_ = false;
    result_ = 3;
  }
  bool running() const { return !done_; }
  bool measured() const { return measured_; }
  uint8_t result() const { return result_; }  // protocol enum calib_result; final unless measured()
  float worst_step_error_rad() const { return worst_rad_; }
  const CalibTable& table() const { return table_; }

 private:
  Params p_;
  CalibTable table_;
  uint32_t phase_ = 0;  // 0: direction check, 1: stepping
  uint32_t step_ = 0;   // electrical full steps commanded so far
  uint32_t wait_ = 0;
  uint32_t n_ = 0;
  int32_t acc_ = 0;  // sum of readings relative to the first of this step
  uint16_t first_ = 0;
  uint16_t dir_ref_ = 0;
  bool done_ = true;
  bool measured_ = false;  // every step measured, finish() not yet run
  uint8_t result_ = 0;
  float worst_rad_ = 0.0f;
};

}  // namespace flaplab

#endif  // FLAPLAB_CALIBRATION_H
