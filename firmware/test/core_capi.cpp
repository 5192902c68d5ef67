// C entry points into the core's parts, for the pytest + ctypes tests of tests/firmware/ (numpy
// references) and for the bench harness. Built as build/firmware/libflaplab_core_test.so.
#include <string.h>

#include "config.h"
#include "fixed_point.h"
#include "pidf.h"
#include "trajectory.h"
#include "validate.h"

using namespace flaplab;

namespace {
Config config_from(const float* f) {
  Config c;
  c.kp_counts_per_rad = f[0];
  c.ki_counts_per_rad_s = f[1];
  c.kd_counts_s_per_rad = f[2];
  c.d_cutoff_hz = f[3];
  c.integral_limit_counts = f[4];
  c.gravity_gain_counts = f[5];
  c.effort_limit_counts = f[6];
  return c;
}
}  // namespace

extern "C" {

// Evaluate one axis (17 coefficients) at n phases given in turns' binary angle; out in rad_q16.
__attribute__((visibility("default"))) void fl_eval_axis(const float* coeffs,
                                                         const uint32_t* phases, int n,
                                                         int32_t* out_q16) {
  TrajectorySpec spec;
  memcpy(spec.coeffs_rad[0], coeffs, sizeof spec.coeffs_rad[0]);
  CompiledTrajectory t;
  compile_trajectory(spec, 6500.0f, &t);
  for (int i = 0; i < n; ++i) out_q16[i] = evaluate_axis_q16(t.axis[0], phases[i]);
}

// Compile a trajectory and run its phase accumulator for n ticks from phase 0; q1 and q2 out
// in rad_q16. Returns period_ticks; *inc gets the phase increment.
__attribute__((visibility("default"))) uint32_t fl_eval_timeline(float rate_hz, float freq_hz,
                                                                 const float* q1c, const float* q2c,
                                                                 int n, int32_t* q1_out,
                                                                 int32_t* q2_out, uint32_t* inc) {
  TrajectorySpec spec;
  spec.frequency_hz = freq_hz;
  memcpy(spec.coeffs_rad[0], q1c, sizeof spec.coeffs_rad[0]);
  memcpy(spec.coeffs_rad[1], q2c, sizeof spec.coeffs_rad[1]);
  CompiledTrajectory t;
  compile_trajectory(spec, rate_hz, &t);
  uint32_t phase = 0;
  for (int i = 0; i < n; ++i) {
    q1_out[i] = evaluate_axis_q16(t.axis[0], phase);
    q2_out[i] = evaluate_axis_q16(t.axis[1], phase);
    phase += t.phase_inc_bam;
  }
  *inc = t.phase_inc_bam;
  return t.period_ticks;
}

__attribute__((visibility("default"))) int32_t fl_sin_q15(uint32_t bam) {
  return sin_q15(bam);
}
__attribute__((visibility("default"))) int32_t fl_smoothstep5_q16(uint32_t s_q20) {
  return smoothstep5_q16(s_q20);
}
__attribute__((visibility("default"))) int32_t fl_lerp_q16(int32_t a, int32_t b, int32_t w) {
  return lerp_q16(a, b, w);
}

// The fixed-point gains of a config (fields 0..6 of SET_CONFIG in `f`), as 7 int32:
// kp_q16, ki_dt_q16, kd_rate_q8, d_alpha_q16, integral_limit_q16, gravity_gain_q16,
// effort_limit_q8.
__attribute__((visibility("default"))) void fl_control_fx(const float* f, float rate_hz,
                                                          int32_t* out) {
  const ControlFx g = make_control_fx(config_from(f), rate_hz);
  out[0] = g.kp_q16;
  out[1] = g.ki_dt_q16;
  out[2] = g.kd_rate_q8;
  out[3] = g.d_alpha_q16;
  out[4] = g.integral_limit_q16;
  out[5] = g.gravity_gain_q16;
  out[6] = g.effort_limit_q8;
}

// Run the PIDF over n ticks of given reference and measurement (rad_q16); u out (counts_q8),
// saturated flags out.
__attribute__((visibility("default"))) void fl_pidf_run(const float* f, float rate_hz,
                                                        const int32_t* ref, const int32_t* meas,
                                                        int n, int32_t* u_q8, uint8_t* saturated) {
  const ControlFx g = make_control_fx(config_from(f), rate_hz);
  Pidf pid;
  pid.reset();
  for (int i = 0; i < n; ++i) {
    const PidfOut o = pid.step(g, ref[i], meas[i]);
    u_q8[i] = o.u_q8;
    saturated[i] = o.saturated ? 1 : 0;
  }
}

// validate_trajectory with explicit limits; returns the code.
__attribute__((visibility("default"))) int fl_validate(uint32_t episode_id, float freq_hz,
                                                       uint8_t uhp, uint8_t rp, const float* q1c,
                                                       const float* q2c, float q1_limit,
                                                       float q2_limit, int capacity, int16_t* index,
                                                       float* value) {
  TrajectorySpec spec;
  spec.episode_id = episode_id;
  spec.frequency_hz = freq_hz;
  spec.unrecorded_half_periods = uhp;
  spec.recorded_periods = rp;
  memcpy(spec.coeffs_rad[0], q1c, sizeof spec.coeffs_rad[0]);
  memcpy(spec.coeffs_rad[1], q2c, sizeof spec.coeffs_rad[1]);
  const TrajectoryLimits lim{q1_limit, q2_limit, 0.1f, 5.0f, capacity};
  const ValidationResult r = validate_trajectory(spec, lim);
  *index = r.detail_index;
  *value = r.detail_value;
  return r.code;
}

__attribute__((visibility("default"))) float fl_whole_period_bound(const float* c) {
  return whole_period_bound(c);
}

}  // extern "C"
