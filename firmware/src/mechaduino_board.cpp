#include "mechaduino_board.h"

#include "arduino_api.h"
#include <string.h>

#include "flash_store.h"
#include "pins.h"
#include "protocol_enums.h"
#include "servo_pwm.h"

namespace mechaduino {

namespace {
// q16 rad per u16 turn: 2 pi * 2^16 / 2^16 ~ 12868 / 2^11 (3 ppm); one whole turn is exactly
// 12868 * 2^16 / 2^11 = 411776.
constexpr int32_t kTurnQ16Num = 12868;
constexpr int32_t kTurnQ16 = kTurnQ16Num << 5;
constexpr int32_t kUnwrapMaxTurns = 5000;  // |q1| stays exact (and in int32 q16) below this
constexpr int32_t kUnwrapMaxU16 = kUnwrapMaxTurns << 16;
}  // namespace

int32_t unwrapped_q1_q16(int32_t turns_acc_u16) {
  // acc = whole turns * 2^16 + frac: the product of whole turns is exact and cannot overflow,
  // the fraction's is below 2^30.
  const int32_t whole = turns_acc_u16 >> 16;  // floor
  const int32_t frac = turns_acc_u16 & 0xFFFF;
  return whole * kTurnQ16 + ((frac * kTurnQ16Num) >> 11);
}

void MechaduinoBoard::begin() {
  pinMode(kPinLed, OUTPUT);
  digitalWrite(kPinLed, LOW);
  driver_.begin();
  encoder_.begin();
  // The hanging rest (q1 = 0): the first good reading at power-up.
  for (int i = 0; i < 8 && !encoder_.read(&rest_raw_u16_); ++i) {
  }
  servo_pwm_begin(kServoCenterCounts);
  uint8_t stored[flaplab::calib_blob_bytes(flaplab::kCalibMaxSteps)];
  flash_store_read(stored, sizeof stored);
  rotor_zero_u16_ = rest_raw_u16_;
  use_table(stored, flaplab::calib_blob_bytes(kStepsPerRev));
}

bool MechaduinoBoard::use_table(const uint8_t* blob, size_t n) {
  flaplab::CalibTable t;
  if (flaplab::calib_parse_blob(blob, n, kStepsPerRev, &t) >= 0) return false;
  // Built into the spare lookup (1025 divisions, ~1 ms) while the tick uses the other; only the
  // pointer, the rest's rotor angle and the re-zero flag change with the tick held.
  flaplab::CalibLookup* spare = lookup_ == &lookups_[0] ? &lookups_[1] : &lookups_[0];
  spare->build(t);
  const uint16_t rest_rotor = spare->rotor_u16(rest_raw_u16_);
  memcpy(blob_, blob, n);  // loop context only (CALIB_READ), no lock needed
  blob_len_ = n;
  lock();
  lookup_ = spare;
  rotor_zero_u16_ = rest_rotor;
  have_angle_ = false;  // q1 restarts from the next reading, relative to the rest
  unlock();
  return true;
}

int32_t MechaduinoBoard::q1_from_rotor(uint16_t rotor) {
  if (!have_angle_) {
    // The rotor's shortest angle from the hanging rest (within half a turn).
    turns_acc_u16_ = static_cast<int16_t>(static_cast<uint16_t>(rotor - rotor_zero_u16_));
    rotor_u16_ = rotor;
    have_angle_ = true;
  }
  turns_acc_u16_ += static_cast<int16_t>(static_cast<uint16_t>(rotor - rotor_u16_));
  if (turns_acc_u16_ > kUnwrapMaxU16) turns_acc_u16_ = kUnwrapMaxU16;
  if (turns_acc_u16_ < -kUnwrapMaxU16) turns_acc_u16_ = -kUnwrapMaxU16;
  rotor_u16_ = rotor;
  return unwrapped_q1_q16(turns_acc_u16_);
}

bool MechaduinoBoard::read_q1(int32_t* q1_q16) {
  uint16_t raw;
  const bool ok = encoder_.read(&raw);
  const flaplab::CalibLookup& lookup = *lookup_;
  const uint16_t rotor = lookup.valid() ? lookup.rotor_u16(raw) : raw;
  *q1_q16 = q1_from_rotor(rotor);
  return ok;
}

void MechaduinoBoard::write_q1_effort(int32_t u_q8) {
  if (!lookup_->valid() || u_q8 == 0) {
    driver_.off();
    return;
  }
  // Electrical angle: N/4 electrical cycles per turn (a full step is 90 electrical degrees),
  // with full step 0 at electrical angle 0 (how the table was measured).
  const uint32_t rotor_bam = static_cast<uint32_t>(rotor_u16_) << 16;
  driver_.set_effort(rotor_bam * (kStepsPerRev / 4u), u_q8);
}

size_t MechaduinoBoard::serial_read(uint8_t* buf, size_t cap) {
  size_t n = 0;
  while (n < cap && SerialUSB.available() > 0) {
    const int c = SerialUSB.read();
    if (c < 0) break;
    buf[n++] = static_cast<uint8_t>(c);
  }
  return n;
}

size_t MechaduinoBoard::serial_write(const uint8_t* buf, size_t n) {
  // Never block: only what the USB endpoint can take now, one packet at most.
  const int room = SerialUSB.availableForWrite();
  if (room <= 0) return 0;
  size_t k = n < static_cast<size_t>(room) ? n : static_cast<size_t>(room);
  if (k > 64) k = 64;
  // The SAMD core answers (size_t)-1 when USB is not configured or its send timed out (the
  // host stopped reading); nothing was taken then, and the caller must see 0, never -1.
  const size_t sent = SerialUSB.write(buf, k);
  return sent <= k ? sent : 0;
}

void MechaduinoBoard::lock() {
  const uint32_t pm = __get_PRIMASK();
  __disable_irq();
  primask_ = pm;
}

void MechaduinoBoard::unlock() {
  __set_PRIMASK(primask_);
}

bool MechaduinoBoard::clock_us(uint32_t* us) const {
  *us = static_cast<uint32_t>(micros());
  return true;
}

bool MechaduinoBoard::calib_begin() {
  flaplab::CalibrationRun::Params p;
  p.steps_per_rev = kStepsPerRev;
  run_.begin(p);
  store_pending_ = false;
  store_done_ = false;
  return true;
}

bool MechaduinoBoard::calib_tick(flaplab::CalibOutcome* out) {
  if (store_pending_) return false;  // loop() is writing the flash
  if (store_done_) {
    store_done_ = false;
    *out = outcome_;
    have_angle_ = false;
    return true;
  }
  uint16_t raw;
  const bool ok = encoder_.read(&raw);
  flaplab::CalibCommand cmd;
  const bool done = run_.tick(raw, ok, &cmd);
  if (cmd.current_q8 > 0) {
    driver_.set_vector(cmd.electrical_bam, cmd.current_q8);
  } else {
    driver_.off();
  }
  if (!done) return false;
  if (run_.measured()) {
    store_pending_ = true;  // service() checks, stores and uses the table; the motor stays off
    return false;
  }
  outcome_.result = run_.result();  // DIRECTION or ABORTED: final already
  outcome_.steps = kStepsPerRev;
  outcome_.detail_value = 0.0f;
  *out = outcome_;
  return true;
}

void MechaduinoBoard::calib_abort() {
  run_.abort();
  driver_.off();
}

uint16_t MechaduinoBoard::calib_blob_size() const {
  return static_cast<uint16_t>(blob_len_);
}

bool MechaduinoBoard::calib_blob_read(uint8_t* out, uint16_t offset, uint16_t n) const {
  if (static_cast<size_t>(offset) + n > blob_len_) return false;
  memcpy(out, blob_ + offset, n);
  return true;
}

int MechaduinoBoard::calib_blob_write(const uint8_t* blob, uint16_t n) {
  flaplab::CalibTable t;
  const int rule = flaplab::calib_parse_blob(blob, n, kStepsPerRev, &t);
  if (rule >= 0) return rule;
  if (!store_blob(blob, n)) return flaplab::kCalibRuleStore;
  use_table(blob, n);
  return -1;
}

bool MechaduinoBoard::store_blob(const uint8_t* blob, size_t n) {
  flash_busy_ = true;
  const bool ok = flash_store_write(blob, n);
  flash_busy_ = false;
  return ok;
}

void MechaduinoBoard::service() {
  if (store_pending_) {
    // The measured table's check (finish(): ~42,000 cycles with divisions) and the flash write
    // run here, in loop context; the tick waits (calib_tick) with the motor off.
    uint8_t result = run_.finish();
    if (result == flaplab::calib_result::OK) {
      uint8_t blob[flaplab::calib_blob_bytes(flaplab::kCalibMaxSteps)];
      const size_t n = flaplab::calib_write_blob(run_.table(), blob, sizeof blob);
      const bool used = n > 0 && store_blob(blob, n) && use_table(blob, n);
      if (!used) result = flaplab::calib_result::INVALID;
    }
    const float worst_rad = run_.worst_step_error_rad();
    lock();
    outcome_.result = result;
    outcome_.steps = kStepsPerRev;
    outcome_.detail_value = worst_rad;
    store_pending_ = false;
    store_done_ = true;
    unlock();
  }
  const int32_t q2 = q2_cmd_q16_;  // one aligned word: read atomically, no lock needed
  const float q2_rad = static_cast<float>(q2) * (1.0f / 65536.0f);
  const float counts = static_cast<float>(kServoCenterCounts) + q2_rad * kServoCountsPerRad;
  servo_pwm_set(static_cast<uint16_t>(counts < 0.0f ? 0.0f : counts + 0.5f));
}

void MechaduinoBoard::show_status(uint8_t state, uint32_t faults, uint32_t now_ms) {
  // LED: off = idle without calibration, on = idle and ready, slow blink (1 Hz) = moving or
  // calibrating, fast blink (5 Hz) = a fault is latched.
  bool on;
  if (faults) {
    on = (now_ms / 100u) & 1u;
  } else if (state == flaplab::state::IDLE) {
    on = lookup_->valid();
  } else {
    on = (now_ms / 500u) & 1u;
  }
  digitalWrite(kPinLed, on ? HIGH : LOW);
}

}  // namespace mechaduino
