#include "mechaduino_board.h"

#include "arduino_api.h"
#include <Servo.h>
#include <string.h>

#include "flash_store.h"
#include "pins.h"
#include "protocol_enums.h"

namespace mechaduino {

namespace {
Servo g_servo;
flaplab::CalibLookup g_fresh_lookup;  // built outside the lock, then copied in (use_table)
constexpr int32_t kTurnQ16Num = 12868;  // 2 pi * 2^16 / 2^16 ~ 12868 / 2^11 (q16 rad per u16 turn)
}  // namespace

void MechaduinoBoard::begin() {
  pinMode(kPinLed, OUTPUT);
  digitalWrite(kPinLed, LOW);
  driver_.begin();
  encoder_.begin();
  g_servo.attach(kPinServo, 500, 2500);
  g_servo.writeMicroseconds(kServoCenterUs);
  uint8_t stored[flaplab::calib_blob_bytes(flaplab::kCalibMaxSteps)];
  flash_store_read(stored, sizeof stored);
  use_table(stored, flaplab::calib_blob_bytes(kStepsPerRev));
}

bool MechaduinoBoard::use_table(const uint8_t* blob, size_t n) {
  flaplab::CalibTable t;
  if (flaplab::calib_parse_blob(blob, n, kStepsPerRev, &t) >= 0) return false;
  // Build outside the lock (1025 divisions, ~1 ms); only the copy is done with the tick held.
  flaplab::CalibLookup& fresh = g_fresh_lookup;
  fresh.build(t);
  lock();
  table_ = t;
  lookup_ = fresh;
  memcpy(blob_, blob, n);
  blob_len_ = n;
  have_angle_ = false;  // re-zero on the next reading
  unlock();
  return true;
}

int32_t MechaduinoBoard::q1_from_rotor(uint16_t rotor) {
  if (!have_angle_) {
    rotor_zero_u16_ = rotor;
    turns_acc_u16_ = 0;
    rotor_u16_ = rotor;
    have_angle_ = true;
  }
  turns_acc_u16_ += static_cast<int16_t>(static_cast<uint16_t>(rotor - rotor_u16_));
  rotor_u16_ = rotor;
  return (turns_acc_u16_ * kTurnQ16Num) >> 11;  // |acc| < 2.5 turns while limits hold
}

bool MechaduinoBoard::read_q1(int32_t* q1_q16) {
  uint16_t raw;
  const bool ok = encoder_.read(&raw);
  const uint16_t rotor = lookup_.valid() ? lookup_.rotor_u16(raw) : raw;
  *q1_q16 = q1_from_rotor(rotor);
  return ok;
}

void MechaduinoBoard::write_q1_effort(int32_t u_q8) {
  if (!lookup_.valid() || u_q8 == 0) {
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
  return SerialUSB.write(buf, k);
}

void MechaduinoBoard::lock() {
  const uint32_t pm = __get_PRIMASK();
  __disable_irq();
  primask_ = pm;
}

void MechaduinoBoard::unlock() { __set_PRIMASK(primask_); }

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
  outcome_.result = run_.result();
  outcome_.steps = kStepsPerRev;
  outcome_.detail_value = run_.worst_step_error_rad();
  if (outcome_.result == flaplab::calib_result::OK) {
    store_pending_ = true;  // finished by service()
    return false;
  }
  *out = outcome_;
  return true;
}

void MechaduinoBoard::calib_abort() {
  run_.abort();
  driver_.off();
}

uint16_t MechaduinoBoard::calib_blob_size() const { return static_cast<uint16_t>(blob_len_); }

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
    uint8_t blob[flaplab::calib_blob_bytes(flaplab::kCalibMaxSteps)];
    const size_t n = flaplab::calib_write_blob(run_.table(), blob, sizeof blob);
    const bool stored = n > 0 && store_blob(blob, n);
    const bool used = stored && use_table(blob, n);
    lock();
    if (!used) outcome_.result = flaplab::calib_result::INVALID;
    store_pending_ = false;
    store_done_ = true;
    unlock();
  }
  int32_t q2;
  lock();
  q2 = q2_cmd_q16_;
  unlock();
  const float q2_rad = static_cast<float>(q2) * (1.0f / 65536.0f);
  const int us = kServoCenterUs + static_cast<int>(q2_rad * kServoUsPerRad);
  if (us != last_servo_us_) {
    g_servo.writeMicroseconds(us);
    last_servo_us_ = us;
  }
}

void MechaduinoBoard::show_status(uint8_t state, uint32_t faults, uint32_t now_ms) {
  // LED: off = idle without calibration, on = idle and ready, slow blink (1 Hz) = moving or
  // calibrating, fast blink (5 Hz) = a fault is latched.
  bool on;
  if (faults) {
    on = (now_ms / 100u) & 1u;
  } else if (state == flaplab::state::IDLE) {
    on = lookup_.valid();
  } else {
    on = (now_ms / 500u) & 1u;
  }
  digitalWrite(kPinLed, on ? HIGH : LOW);
}

}  // namespace mechaduino
