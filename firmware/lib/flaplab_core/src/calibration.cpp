#include "calibration.h"

#include <string.h>

#include "protocol/crc32.h"
#include "protocol/protocol_schema.h"
#include "protocol/wire.h"
#include "protocol_enums.h"

namespace flaplab {

namespace w = protocol::wire;

namespace {
constexpr float kTwoPi = 6.28318530717958647692f;
constexpr uint32_t kQuarterTurnBam = 0x40000000u;  // one full step = 90 electrical degrees

int32_t step_of(const CalibTable& t, int i) {
  const int n = t.steps_per_rev;
  const uint16_t d = static_cast<uint16_t>(t.points[(i + 1) % n] - t.points[i]);
  return t.direction * static_cast<int16_t>(d);
}
}  // namespace

int calib_parse_blob(const uint8_t* b, size_t n, uint16_t expected_steps, CalibTable* out) {
  if (n < kCalibHeaderBytes || w::get_u32(b) != protocol::CALIB_MAGIC) return 0;
  if (w::get_u16(b + 4) != kCalibBlobVersion) return 1;
  const uint16_t steps = w::get_u16(b + 6);
  if (steps != expected_steps || steps > kCalibMaxSteps || steps < 4 ||
      n != calib_blob_bytes(steps))
    return 2;
  const int8_t dir = w::get_i8(b + 8);
  if (dir != 1 && dir != -1) return 3;
  const uint32_t crc =
      protocol::crc32(b + kCalibHeaderBytes, n - kCalibHeaderBytes, protocol::crc32(b, 12));
  if (crc != w::get_u32(b + 12)) return 4;
  CalibTable t;
  t.steps_per_rev = steps;
  t.direction = dir;
  for (uint16_t i = 0; i < steps; ++i) t.points[i] = w::get_u16(b + kCalibHeaderBytes + 2u * i);
  const int32_t nominal = 65536 / steps;
  const int32_t tol = nominal / 5;
  for (int i = 0; i < steps; ++i) {
    const int32_t d = step_of(t, i);
    if (d < nominal - tol || d > nominal + tol) return 5;
  }
  *out = t;
  return -1;
}

size_t calib_write_blob(const CalibTable& t, uint8_t* out, size_t cap) {
  const size_t n = calib_blob_bytes(t.steps_per_rev);
  if (cap < n) return 0;
  memset(out, 0, kCalibHeaderBytes);
  w::put_u32(out, protocol::CALIB_MAGIC);
  w::put_u16(out + 4, kCalibBlobVersion);
  w::put_u16(out + 6, t.steps_per_rev);
  w::put_i8(out + 8, t.direction);
  for (uint16_t i = 0; i < t.steps_per_rev; ++i)
    w::put_u16(out + kCalibHeaderBytes + 2u * i, t.points[i]);
  w::put_u32(out + 12, protocol::crc32(out + kCalibHeaderBytes, n - kCalibHeaderBytes,
                                       protocol::crc32(out, 12)));
  return n;
}

float calib_worst_step_error_rad(const CalibTable& t) {
  const int32_t nominal = 65536 / t.steps_per_rev;
  int32_t worst = 0;
  for (int i = 0; i < t.steps_per_rev; ++i) {
    int32_t e = step_of(t, i) - nominal;
    if (e < 0) e = -e;
    if (e > worst) worst = e;
  }
  return static_cast<float>(worst) * (kTwoPi / 65536.0f);
}

void CalibLookup::build(const CalibTable& t) {
  const int n = t.steps_per_rev;
  direction_ = t.direction;
  origin_ = t.points[0];
  // Direction-relative encoder offsets of the points: 0 = d_0 < d_1 < ... < d_{N-1} < 65536.
  uint32_t d[kCalibMaxSteps + 1];
  for (int i = 0; i < n; ++i)
    d[i] = static_cast<uint16_t>(direction_ * static_cast<int32_t>(t.points[i] - origin_));
  d[n] = 65536;
  int seg = 0;
  for (uint32_t k = 0; k <= 1024; ++k) {
    const uint32_t e = k << 6;  // 0 .. 65536
    while (seg < n - 1 && e >= d[seg + 1]) ++seg;
    // rotor = (seg + (e - d_seg) / (d_seg+1 - d_seg)) * 65536 / N, in u16 turns (wraps at 1 turn)
    const uint32_t frac = ((e - d[seg]) << 16) / (d[seg + 1] - d[seg]);  // (e - d_seg) < 2^15
    const uint32_t r = ((static_cast<uint32_t>(seg) << 16) + frac) / static_cast<uint32_t>(n);
    inverse_[k] = static_cast<uint16_t>(r);
  }
  valid_ = true;
}

void CalibrationRun::begin(const Params& p) {
  p_ = p;
  table_ = CalibTable();
  table_.steps_per_rev = p.steps_per_rev;
  phase_ = 0;
  step_ = 0;
  wait_ = 0;
  n_ = 0;
  acc_ = 0;
  done_ = false;
  measured_ = false;
  result_ = calib_result::ABORTED;
  worst_rad_ = 0.0f;
}

bool CalibrationRun::tick(uint16_t enc, bool ok, CalibCommand* cmd) {
  cmd->current_q8 = done_ ? 0 : p_.current_q8;
  cmd->electrical_bam = step_ * kQuarterTurnBam;
  if (done_) return true;
  if (wait_ < p_.settle_ticks) {  // let the rotor settle on the commanded step
    ++wait_;
    return false;
  }
  if (!ok) return false;  // a bad frame is not averaged in
  if (n_ == 0) first_ = enc;
  acc_ += static_cast<int16_t>(static_cast<uint16_t>(enc - first_));
  if (++n_ < p_.samples) return false;
  const uint16_t mean = static_cast<uint16_t>(first_ + acc_ / static_cast<int32_t>(n_));
  n_ = 0;
  acc_ = 0;
  wait_ = 0;
  if (phase_ == 0) {
    if (step_ == 0) {
      dir_ref_ = mean;  // reading at electrical step 0
      step_ = 1;
      return false;
    }
    // One full step moved the reading by ~65536/N: its sign is the direction.
    const int32_t moved = static_cast<int16_t>(static_cast<uint16_t>(mean - dir_ref_));
    const int32_t nominal = 65536 / p_.steps_per_rev;
    const int32_t mag = moved < 0 ? -moved : moved;
    if (mag < nominal / 2 || mag > nominal * 2) {
      result_ = calib_result::DIRECTION;
      done_ = true;
      cmd->current_q8 = 0;
      return true;
    }
    table_.direction = moved > 0 ? 1 : -1;
    phase_ = 1;
    step_ = 0;  // back to step 0 and record every step from there
    return false;
  }
  table_.points[step_] = mean;
  if (++step_ < p_.steps_per_rev) return false;
  measured_ = true;  // finish() checks the table, in loop context
  done_ = true;
  cmd->current_q8 = 0;
  return true;
}

uint8_t CalibrationRun::finish() {
  if (!measured_) return result_;
  // Validate what was measured by the same rules as an imported table.
  uint8_t blob[calib_blob_bytes(kCalibMaxSteps)];
  const size_t len = calib_write_blob(table_, blob, sizeof blob);
  CalibTable check;
  worst_rad_ = calib_worst_step_error_rad(table_);
  result_ = calib_parse_blob(blob, len, p_.steps_per_rev, &check) < 0 ? calib_result::OK
                                                                      : calib_result::INVALID;
  measured_ = false;
  return result_;
}

}  // namespace flaplab
