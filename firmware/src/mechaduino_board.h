// The Mechaduino implementation of flaplab::Board.
//
// q1: the AS5047 reading mapped through the calibration table to the rotor angle, unwrapped
// (continuous over turns, exact to +-5000 turns) and taken relative to the hanging rest
// position: the encoder reading at boot (power the rig up with the wing hanging at rest), which
// is q1 = 0. Whenever the table changes (a calibration run, an import) the rest reading is
// mapped through the new table and q1 restarts from the rotor's shortest angle to it, so q1 = 0
// stays the hanging rest, not wherever the shaft is then. Without a valid table q1 is the raw
// encoder angle, the motor is left unpowered and the core latches NO_CALIBRATION.
// The lookup is double-buffered: a new table is built into the spare one in loop context and
// swapped in under the lock by a pointer (a few cycles with interrupts off).
// q1 effort: commutation through the sine table (a4954.h) from the rotor's electrical angle.
// q2: the servo command, posted from loop() (service()) to the hardware PWM (servo_pwm.h).
// Serial: SerialUSB, read without blocking, written only as much as availableForWrite() says,
// at most 64 bytes (one USB packet) per write; a write the USB stack refuses (not configured,
// or the host stopped reading: it answers (size_t)-1) takes nothing.
#ifndef FLAPLAB_MECHADUINO_BOARD_H
#define FLAPLAB_MECHADUINO_BOARD_H

#include <stddef.h>
#include <stdint.h>

#include "a4954.h"
#include "as5047.h"
#include "board.h"
#include "calibration.h"
#include "calibrator.h"

namespace mechaduino {

// q16 rad of an unwrapped rotor angle in u16 turns (exact to the u16 count over +-5000 turns;
// tick context, no division, no 64-bit product).
int32_t unwrapped_q1_q16(int32_t turns_acc_u16);

// The board's tick I/O, USB byte channel and lock (flaplab::Board) and its calibrator (the run
// and the table in flash), sharing the encoder and the driver.
class MechaduinoBoard final : public flaplab::Board, public flaplab::Calibrator {
 public:
  void begin();    // setup(): pins, encoder, driver, servo, stored calibration
  void service();  // loop(): servo command, calibration store, LED

  // tick context
  bool read_q1(int32_t* q1_q16) override;
  void write_q1_effort(int32_t u_q8) override;
  void write_q2_angle(int32_t q2_q16) override { q2_cmd_q16_ = q2_q16; }

  // loop context
  size_t serial_read(uint8_t* buf, size_t cap) override;
  size_t serial_write(const uint8_t* buf, size_t n) override;
  void lock() override;
  void unlock() override;
  bool clock_us(uint32_t* us) const override;  // micros(): SysTick, not TC5
  bool encoder_diagnostics(uint16_t* diag) const override {
    *diag = encoder_.diagnostics();  // one aligned halfword, written by the tick
    return true;
  }

  flaplab::Calibrator* calibrator() override { return this; }

  // flaplab::Calibrator
  bool calibration_valid() const override { return lookup_->valid(); }
  bool calib_begin() override;
  bool calib_tick(flaplab::CalibOutcome* out) override;
  void calib_abort() override;
  uint16_t calib_blob_size() const override;
  bool calib_blob_read(uint8_t* out, uint16_t offset, uint16_t n) const override;
  int calib_blob_write(const uint8_t* blob, uint16_t n) override;

  // True while NVMCTRL stalls the flash (an erase/write): the tick is late then by design, not
  // an overrun.
  bool flash_busy() const { return flash_busy_; }

  // For the LED: the core's state and faults, set by main.cpp.
  void show_status(uint8_t state, uint32_t faults, uint32_t now_ms);

 private:
  bool use_table(const uint8_t* blob, size_t n);  // validate + build + swap in the lookup
  int32_t q1_from_rotor(uint16_t rotor_u16);

  As5047 encoder_;
  A4954 driver_;
  flaplab::CalibLookup lookups_[2];
  const flaplab::CalibLookup* volatile lookup_ = &lookups_[0];  // the tick's; the other is spare
  flaplab::CalibrationRun run_;
  uint8_t blob_[flaplab::calib_blob_bytes(flaplab::kCalibMaxSteps)] = {};  // loop context only
  size_t blob_len_ = 0;
  uint16_t rest_raw_u16_ = 0;  // encoder reading at boot: the hanging rest, q1 = 0

  // tick-side state
  uint16_t rotor_u16_ = 0;       // last rotor angle (u16 turns from full step 0)
  uint16_t rotor_zero_u16_ = 0;  // the rest's rotor angle through the current table
  int32_t turns_acc_u16_ = 0;    // unwrapped rotor angle - zero, u16 turns
  volatile bool have_angle_ = false;
  volatile int32_t q2_cmd_q16_ = 0;
  volatile bool store_pending_ = false;  // calibration finished OK, loop() stores it
  volatile bool store_done_ = false;
  flaplab::CalibOutcome outcome_{};

  volatile bool flash_busy_ = false;
  bool store_blob(const uint8_t* blob, size_t n);
  uint32_t primask_ = 0;
};

}  // namespace mechaduino

#endif  // FLAPLAB_MECHADUINO_BOARD_H
