// The SIL's board: the Mechaduino's part played on the PC (sil_board.cpp runs the core with it
// in lockstep with a plant): measured q1 in, effort and q2 out, serial bytes through bounded
// buffers like the board's USB endpoint. Its calibrator keeps a table as a board keeps one in
// flash (export and import work), but runs no calibration (CALIB_RUN: UNSUPPORTED). PC code:
// heap and double allowed. In a header so the board conformance test runs on it too.
#ifndef FLAPLAB_SIL_BOARD_H
#define FLAPLAB_SIL_BOARD_H

#include <math.h>
#include <string.h>

#include <vector>

#include "board.h"
#include "calibration.h"

namespace flaplab_sil {

constexpr size_t kRxCapacity = 4096;     // the device's receive buffer
constexpr size_t kTxCapacity = 1 << 20;  // bytes the "USB link" holds before the core must wait
constexpr double kQ16 = 65536.0;
constexpr uint16_t kStepsPerRev = 200;  // the SIL's motor: a 1.8 degree stepper

// The SIL's calibration table: the plant measures q1 directly and needs none, but the table is
// kept (across sil_reset, like flash), validated on import with the board's rules, exported as
// stored. It starts as the ideal table of a 200-step motor.
class SilCalibrator final : public flaplab::Calibrator {
 public:
  SilCalibrator() {
    flaplab::CalibTable t;
    t.steps_per_rev = kStepsPerRev;
    t.direction = 1;
    for (uint16_t i = 0; i < kStepsPerRev; ++i)
      t.points[i] = static_cast<uint16_t>((static_cast<uint32_t>(i) * 65536u) / kStepsPerRev);
    blob_len_ = static_cast<uint16_t>(flaplab::calib_write_blob(t, blob_, sizeof blob_));
  }
  bool calibration_valid() const override { return blob_len_ > 0; }
  bool calib_run_supported() const override { return false; }
  bool calib_begin() override { return false; }
  bool calib_tick(flaplab::CalibOutcome* out) override {
    *out = flaplab::CalibOutcome{3, 0, 0.0f};  // ABORTED: never begun
    return true;
  }
  void calib_abort() override {}
  uint16_t calib_blob_size() const override { return blob_len_; }
  bool calib_blob_read(uint8_t* out, uint16_t offset, uint16_t n) const override {
    if (static_cast<size_t>(offset) + n > blob_len_) return false;
    memcpy(out, blob_ + offset, n);
    return true;
  }
  int calib_blob_write(const uint8_t* data, uint16_t n) override {
    flaplab::CalibTable t;
    const int rule = flaplab::calib_parse_blob(data, n, kStepsPerRev, &t);
    if (rule >= 0) return rule;
    memcpy(blob_, data, n);
    blob_len_ = n;
    return -1;
  }

 private:
  uint8_t blob_[flaplab::calib_blob_bytes(flaplab::kCalibMaxSteps)] = {};
  uint16_t blob_len_ = 0;
};

// lround(v) for |v| <= 2^31 (the clamped measurement), without the libm call every tick made:
// v's integer part (exact) and its fraction (exact, |v| < 2^52), rounded half away from zero.
inline int32_t round_half_away(double v) {
  const int64_t t = static_cast<int64_t>(v);
  const double frac = v - static_cast<double>(t);
  return static_cast<int32_t>(frac >= 0.5 ? t + 1 : frac <= -0.5 ? t - 1 : t);
}

class SilBoard final : public flaplab::Board {
 public:
  bool read_q1(int32_t* q1_q16) override {
    double v = q1_meas_rad * kQ16;
    if (!(v == v)) v = 0.0;  // NaN from a broken plant: report as a bad frame below
    if (v > 2.0e9) v = 2.0e9;
    if (v < -2.0e9) v = -2.0e9;
    const bool ok = isfinite(q1_meas_rad);
    if (ok) last_good_q16 = round_half_away(v);
    *q1_q16 = last_good_q16;
    return ok;
  }
  void write_q1_effort(int32_t u_q8) override { u_q8_ = u_q8; }
  void write_q2_angle(int32_t q2_q16) override { q2_q16_ = q2_q16; }
  flaplab::Calibrator* calibrator() override { return &calib; }
  // The SIL's clock is the simulation's: sim_ticks control periods (sil_run counts them). It has
  // no encoder diagnostics.
  bool clock_us(uint32_t* us) const override {
    *us = static_cast<uint32_t>(
        static_cast<uint64_t>(llround(static_cast<double>(sim_ticks) * 1e6 / loop_rate_hz)));
    return true;
  }
  // SIL_RESTART: the request is kept for the SIL's owner (sil_take_restart), which starts the
  // plant and the link's fault draws of that key before the next tick.
  bool restart_supported() const override { return true; }
  void restart(uint32_t episode, uint32_t attempt) override {
    restart_pending = true;
    restart_episode = episode;
    restart_attempt = attempt;
    last_good_q16 = 0;
    u_q8_ = 0;
    q2_q16_ = 0;
  }

  size_t serial_read(uint8_t* buf, size_t cap) override {
    const size_t avail = rx.size() - rx_head;
    const size_t n = avail < cap ? avail : cap;
    if (n) {
      memcpy(buf, rx.data() + rx_head, n);
      rx_head += n;
      if (rx_head == rx.size()) {
        rx.clear();
        rx_head = 0;
      }
    }
    return n;
  }
  size_t serial_write(const uint8_t* buf, size_t n) override {
    const size_t room = kTxCapacity - tx_pending();
    const size_t k = n < room ? n : room;
    tx.insert(tx.end(), buf, buf + k);
    return k;
  }
  size_t rx_pending() const { return rx.size() - rx_head; }
  size_t tx_pending() const { return tx.size() - tx_head; }
  void clear_io() {
    rx.clear();
    rx_head = 0;
    tx.clear();
    tx_head = 0;
  }

  double q1_meas_rad = 0.0;
  double loop_rate_hz = 6500.0;
  uint64_t sim_ticks = 0;
  int32_t last_good_q16 = 0;
  int32_t u_q8_ = 0;
  int32_t q2_q16_ = 0;
  std::vector<uint8_t> rx;
  size_t rx_head = 0;
  std::vector<uint8_t> tx;
  size_t tx_head = 0;
  SilCalibrator calib;
  bool restart_pending = false;
  uint32_t restart_episode = 0;
  uint32_t restart_attempt = 0;
};

}  // namespace flaplab_sil

#endif  // FLAPLAB_SIL_BOARD_H
