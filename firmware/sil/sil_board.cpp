// SIL board layer: the firmware core on the PC, in lockstep with a plant given as a C function
// pointer (sil_api.h). It plays the Mechaduino's part: measured q1 in, effort and q2 out, serial
// bytes through bounded buffers like the board's USB endpoint. PC code: heap and double allowed.
#include <math.h>
#include <string.h>

#include <new>
#include <vector>

#include "controller.h"
#include "core.h"
#include "sil_board.h"
#include "validate.h"

#pragma GCC visibility push(default)
#include "sil_api.h"
#pragma GCC visibility pop

namespace {

using flaplab_sil::kQ16;
using flaplab_sil::kRxCapacity;
using flaplab_sil::SilBoard;

constexpr double kLoopRateHz = 6500.0;

flaplab::DeviceInfo sil_info(float gravity_gain_counts) {
  flaplab::DeviceInfo info;
  info.device_kind = static_cast<uint8_t>(flaplab::protocol::DeviceKind::SIL);
  info.limits.loop_rate_hz = static_cast<float>(kLoopRateHz);
  info.limits.q1_hard_limit_rad = 3.14159265f;
  info.limits.q2_hard_limit_rad = 1.57079633f;
  info.limits.effort_max_counts = flaplab::protocol::EFFORT_MAX_COUNTS;  // the board's
  info.gravity_gain_counts = gravity_gain_counts;
  return info;
}

}  // namespace

struct sil_device {
  sil_device(sil_plant_step_fn fn, double* ctx, float gravity_gain)
      : plant(fn), plant_ctx(ctx), core(board, sil_info(gravity_gain)) {}
  sil_plant_step_fn plant;
  double* plant_ctx;
  SilBoard board;
  flaplab::Core core;
  uint64_t ticks = 0;
  sil_tick_record last{};
};

namespace {
void fill_record(const sil_device* d, double q1_seen, sil_tick_record* r) {
  const flaplab::Controller& c = d->core.controller();
  const flaplab::TickSnapshot& s = c.last();
  r->tick = d->ticks;
  r->q1_meas_rad = q1_seen;
  r->q1_ref_rad = s.q1_ref_q16 / kQ16;
  r->q2_cmd_rad = s.q2_cmd_q16 / kQ16;
  r->u_counts = s.u_q8 / 256.0;
  r->state = c.state();
  r->faults = c.faults();
}

// One lockstep tick (sil_api.h, sil_run: core tick, plant step, core poll); returns the
// measurement the core saw in it.
inline double lockstep_tick(sil_device* dev, double dt) {
  SilBoard& b = dev->board;
  const double q1_seen = b.q1_meas_rad;
  dev->core.tick();
  const double u = b.u_q8_ / 256.0;
  const double q2 = b.q2_q16_ / kQ16;
  dev->plant(dev->plant_ctx, u, q2, dt, &b.q1_meas_rad);
  dev->core.poll();
  ++dev->ticks;
  b.sim_ticks = dev->ticks;
  return q1_seen;
}
}  // namespace

extern "C" {

sil_device* sil_create(sil_plant_step_fn plant, double* plant_ctx, double q1_initial_meas_rad,
                       float gravity_gain_counts) {
  if (plant == nullptr || !isfinite(gravity_gain_counts) || fabsf(gravity_gain_counts) > 10000.0f)
    return nullptr;
  sil_device* d = new (std::nothrow) sil_device(plant, plant_ctx, gravity_gain_counts);
  if (d == nullptr) return nullptr;
  d->board.q1_meas_rad = q1_initial_meas_rad;
  d->board.loop_rate_hz = kLoopRateHz;
  d->board.rx.reserve(kRxCapacity);
  d->core.boot();
  fill_record(d, q1_initial_meas_rad, &d->last);
  return d;
}

void sil_destroy(sil_device* dev) {
  delete dev;
}

void sil_reset(sil_device* dev, double q1_meas_rad) {
  dev->board.clear_io();
  dev->board.q1_meas_rad = q1_meas_rad;
  dev->board.u_q8_ = 0;
  dev->core.boot();
}

double sil_loop_rate_hz(const sil_device* dev) {
  (void)dev;
  return kLoopRateHz;
}

uint64_t sil_ticks(const sil_device* dev) {
  return dev->ticks;
}

size_t sil_rx(sil_device* dev, const uint8_t* data, size_t n) {
  SilBoard& b = dev->board;
  const size_t room = kRxCapacity - b.rx_pending();
  const size_t k = n < room ? n : room;
  b.rx.insert(b.rx.end(), data, data + k);
  return k;
}

size_t sil_tx_pending(const sil_device* dev) {
  return dev->board.tx_pending();
}

size_t sil_tx(sil_device* dev, uint8_t* buf, size_t cap) {
  SilBoard& b = dev->board;
  const size_t avail = b.tx_pending();
  const size_t n = avail < cap ? avail : cap;
  memcpy(buf, b.tx.data() + b.tx_head, n);
  b.tx_head += n;
  if (b.tx_head == b.tx.size()) {
    b.tx.clear();
    b.tx_head = 0;
  }
  return n;
}

uint64_t sil_run(sil_device* dev, uint64_t max_ticks, size_t tx_threshold, sil_tick_record* trace,
                 size_t trace_cap) {
  SilBoard& b = dev->board;
  const double dt = 1.0 / kLoopRateHz;
  uint64_t done = 0;
  while (done < max_ticks) {
    const double q1_seen = lockstep_tick(dev, dt);
    if (trace != nullptr && done < trace_cap) fill_record(dev, q1_seen, &trace[done]);
    ++done;
    if ((tx_threshold != 0 && b.tx_pending() >= tx_threshold) || b.restart_pending) {
      fill_record(dev, q1_seen, &dev->last);
      return done;
    }
    if (done == max_ticks) fill_record(dev, q1_seen, &dev->last);
  }
  return done;
}

void sil_last(const sil_device* dev, sil_tick_record* out) {
  *out = dev->last;
}

void sil_poll(sil_device* dev) {
  dev->core.poll();
}

int sil_take_restart(sil_device* dev, uint32_t* episode, uint32_t* attempt) {
  SilBoard& b = dev->board;
  if (!b.restart_pending) return 0;
  b.restart_pending = false;
  *episode = b.restart_episode;
  *attempt = b.restart_attempt;
  return 1;
}

const uint8_t* sil_restart_flag(const sil_device* dev) {
  static_assert(sizeof(bool) == 1, "the flag is read as one byte");
  return reinterpret_cast<const uint8_t*>(&dev->board.restart_pending);
}

void sil_restart_plant(sil_device* dev, double q1_meas_rad) {
  dev->board.q1_meas_rad = q1_meas_rad;
  fill_record(dev, q1_meas_rad, &dev->last);
}

int sil_resting(const sil_device* dev) {
  const flaplab::Controller& c = dev->core.controller();
  const uint8_t st = c.state();
  if (st == flaplab::state::IDLE) return 1;
  if (st == flaplab::state::HOLD) return c.queued() == 0 ? 1 : 0;
  if (st == flaplab::state::FAULT) {
    // at rest once the effort is cut (the loop drives nothing, q2 holds where it was) or the
    // fault's soft stop has blended the reference to rest: from then on nothing the device does
    // depends on how long the host takes to clear it
    if (c.effort_cut()) return 1;
    const flaplab::TickSnapshot& s = c.last();
    return (s.q1_ref_q16 == 0 && s.q2_cmd_q16 == 0) ? 1 : 0;
  }
  return 0;
}

uint32_t sil_watchdog_ms(const sil_device* dev) {
  return dev->core.controller().config().watchdog_ms;
}

uint64_t sil_run_active(sil_device* dev, uint64_t max_ticks, size_t tx_threshold) {
  const double dt = 1.0 / kLoopRateHz;
  uint64_t done = 0;
  double q1_seen = 0.0;
  while (done < max_ticks && !sil_resting(dev)) {
    q1_seen = lockstep_tick(dev, dt);
    ++done;
    if (tx_threshold != 0 && dev->board.tx_pending() >= tx_threshold) break;
  }
  if (done != 0) fill_record(dev, q1_seen, &dev->last);  // sil_last: the last tick run
  return done;
}

size_t sil_rx_room(const sil_device* dev) {
  return kRxCapacity - dev->board.rx_pending();
}

int sil_validate_trajectory(const sil_device* dev, float frequency_hz, const float* q1_coeffs,
                            const float* q2_coeffs, size_t n_coeffs, int16_t* detail_index,
                            float* detail_value) {
  flaplab::TrajectorySpec spec;
  spec.frequency_hz = frequency_hz;
  const size_t n =
      n_coeffs < static_cast<size_t>(flaplab::kCoeffsPerAxis) ? n_coeffs : flaplab::kCoeffsPerAxis;
  for (size_t i = 0; i < n; ++i) {
    spec.coeffs_rad[0][i] = q1_coeffs[i];
    spec.coeffs_rad[1][i] = q2_coeffs[i];
  }
  flaplab::ValidationResult r = flaplab::validate_trajectory(spec, dev->core.trajectory_limits());
  if (r.code != flaplab::nack::NOT_FINITE && n_coeffs > n) {
    // Coefficients beyond the device's capacity (only reachable through this call).
    for (int a = 0; a < 2; ++a) {
      const float* c = a == 0 ? q1_coeffs : q2_coeffs;
      for (size_t i = n; i < n_coeffs; ++i) {
        if (c[i] != 0.0f) {
          r.code = flaplab::nack::HARMONIC_CAPACITY;
          r.detail_index = static_cast<int16_t>(a * flaplab::kCoeffsPerAxis + static_cast<int>(i));
          r.detail_value = c[i];
          a = 2;
          break;
        }
      }
    }
  }
  if (detail_index) *detail_index = r.detail_index;
  if (detail_value) *detail_value = r.detail_value;
  return r.code;
}

}  // extern "C"
