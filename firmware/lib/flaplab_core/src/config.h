// Controller and safety configuration: the SET_CONFIG/CONFIG fields (Config, its converters and
// range checks: config_fields.h, generated from protocol/messages.toml [[config]]) and the
// fixed-point form the tick uses (made once, in loop() context, when a config is applied).
#ifndef FLAPLAB_CONFIG_H
#define FLAPLAB_CONFIG_H

#include <stdint.h>

#include "config_fields.h"

namespace flaplab {

// Fixed-point form for the tick (see pidf.h for the equations).
struct ControlFx {
  int32_t kp_q16;       // counts/rad
  int32_t ki_dt_q16;    // counts/rad added per tick
  int32_t kd_rate_q8;   // counts per rad of per-tick change (kd * rate)
  int32_t d_alpha_q16;  // derivative low-pass coefficient, 1 - exp(-2 pi fc / rate)
  int32_t integral_limit_q16;
  int32_t gravity_gain_q16;
  int32_t effort_limit_q8;
  int32_t q1_limit_q16;
  int32_t q2_limit_q16;
  int32_t tracking_limit_q16;
  int32_t q2_step_q16;   // rate limit per tick
  uint32_t blend_ticks;  // round(blend_s * rate), >= 1
  uint32_t blend_inv;    // round(2^31 / blend_ticks): s_q15 = (k * blend_inv) >> 16
  uint32_t watchdog_ticks;
  uint32_t telemetry_decimation;
  // RUNAWAY's velocity criterion: |q1 now - q1 velocity_window_ticks ago| > runaway_travel_q16
  uint32_t velocity_window_ticks;  // round(kRunawayVelocityWindowS * rate), >= 1
  int32_t runaway_travel_q16;      // runaway_velocity_rad_s * velocity_window_ticks / rate, q16
};

// The window of RUNAWAY's velocity criterion (config runaway_velocity_rad_s): q1's travel over
// this long, checked once per window, so encoder noise (a count is 0.38 mrad) does not count.
constexpr float kRunawayVelocityWindowS = 0.01f;

// c must be valid. loop_rate_hz > 0.
ControlFx make_control_fx(const Config& c, float loop_rate_hz);

}  // namespace flaplab

#endif  // FLAPLAB_CONFIG_H
