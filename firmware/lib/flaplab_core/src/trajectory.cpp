#include "trajectory.h"

#include <math.h>

namespace flaplab {

namespace {

constexpr float kTwoPi = 6.28318530717958647692f;
constexpr float kQ24 = 16777216.0f;
constexpr float kTableUnit =
    32768.0f / 32767.0f;  // sin_q15 returns 32767*sin; mul_q15 divides by 32768

int32_t to_q24(float x) {
  return static_cast<int32_t>(lroundf(x * kQ24));
}

// A turn fraction t (any sign) to a binary angle, modulo one turn. In two 16-bit halves, so no
// float -> 64-bit conversion (libgcc does that one in double precision on Cortex-M0+).
uint32_t turns_to_bam(float t) {
  const float frac = t - floorf(t);  // [0, 1]
  const float hi_f = floorf(frac * 65536.0f);
  const uint32_t hi = static_cast<uint32_t>(hi_f);  // 0..65536
  const uint32_t lo = static_cast<uint32_t>(lroundf((frac * 65536.0f - hi_f) * 65536.0f));
  return (hi << 16) + lo;  // wraps modulo 2^32
}

}  // namespace

void compile_trajectory(const TrajectorySpec& spec, float loop_rate_hz, CompiledTrajectory* out) {
  CompiledTrajectory t;
  t.episode_id = spec.episode_id;
  for (int a = 0; a < kAxes; ++a) {
    const float* c = spec.coeffs_rad[a];
    AxisFx& ax = t.axis[a];
    ax.dc_q24 = to_q24(c[0]);
    ax.harmonics = 0;
    for (int n = 1; n <= kHarmonicsPerAxis; ++n) {
      const float an = c[2 * n - 1];
      const float bn = c[2 * n];
      const float r = sqrtf(an * an + bn * bn);
      const int32_t amp = to_q24(r * kTableUnit);
      ax.amp_q24[n - 1] = amp;
      ax.phase_bam[n - 1] = amp == 0 ? 0u : turns_to_bam(0.25f - atan2f(bn, an) / kTwoPi);
      if (amp != 0) ax.harmonics = static_cast<uint8_t>(n);
    }
  }
  uint32_t period = static_cast<uint32_t>(lroundf(loop_rate_hz / spec.frequency_hz));
  if (period < 1) period = 1;
  t.period_ticks = period;
  t.phase_inc_bam = static_cast<uint32_t>(((uint64_t{1} << 32) + period / 2) / period);
  t.settle_ticks = (static_cast<uint32_t>(spec.unrecorded_half_periods) * period + 1u) / 2u;
  t.record_ticks = static_cast<uint32_t>(spec.recorded_periods) * period;
  *out = t;
}

}  // namespace flaplab
