#include "config.h"

#include <math.h>

namespace flaplab {

namespace {
constexpr float kTwoPi = 6.28318530717958647692f;

int32_t fx(float v, float scale) {
  return static_cast<int32_t>(lroundf(v * scale));
}
}  // namespace

ControlFx make_control_fx(const Config& c, float rate) {
  ControlFx f;
  f.kp_q16 = fx(c.kp_counts_per_rad, config_scale::kp_counts_per_rad);
  f.ki_dt_q16 = fx(c.ki_counts_per_rad_s / rate, config_scale::ki_counts_per_rad_s);
  f.kd_rate_q8 = fx(c.kd_counts_s_per_rad * rate, config_scale::kd_counts_s_per_rad);
  f.d_alpha_q16 = fx(1.0f - expf(-kTwoPi * c.d_cutoff_hz / rate), 65536.0f);
  f.integral_limit_q16 = fx(c.integral_limit_counts, config_scale::integral_limit_counts);
  f.gravity_gain_q16 = fx(c.gravity_gain_counts, config_scale::gravity_gain_counts);
  f.effort_limit_q8 = fx(c.effort_limit_counts, config_scale::effort_limit_counts);
  f.q1_limit_q16 = fx(c.q1_limit_rad, config_scale::q1_limit_rad);
  f.q2_limit_q16 = fx(c.q2_limit_rad, config_scale::q2_limit_rad);
  f.tracking_limit_q16 = fx(c.tracking_limit_rad, config_scale::tracking_limit_rad);
  int32_t step = fx(c.q2_rate_limit_rad_s / rate, config_scale::q2_rate_limit_rad_s);
  f.q2_step_q16 = step < 1 ? 1 : step;
  uint32_t bt = static_cast<uint32_t>(lroundf(c.blend_s * rate));
  f.blend_ticks = bt < 1 ? 1 : bt;
  f.blend_inv = static_cast<uint32_t>(((uint64_t{1} << 31) + f.blend_ticks / 2) / f.blend_ticks);
  f.watchdog_ticks =
      static_cast<uint32_t>(lroundf(static_cast<float>(c.watchdog_ms) * rate / 1000.0f));
  f.telemetry_decimation = c.telemetry_decimation;
  const long window = lroundf(kRunawayVelocityWindowS * rate);
  f.velocity_window_ticks = window < 1 ? 1u : static_cast<uint32_t>(window);
  const float travel =
      c.runaway_velocity_rad_s * static_cast<float>(f.velocity_window_ticks) / rate;
  f.runaway_travel_q16 = travel * 65536.0f < 2.0e9f ? fx(travel, 65536.0f) : 2000000000;
  return f;
}

}  // namespace flaplab
