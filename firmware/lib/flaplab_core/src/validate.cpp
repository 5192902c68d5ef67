#include "validate.h"

#include <math.h>

#include "protocol_enums.h"
#include "tables.h"

namespace flaplab {

namespace {
constexpr float kH = 6.28318530717958647692f / 512.0f;
constexpr float kCurvatureFactor = kH * kH / 8.0f;
}  // namespace

float whole_period_bound(const float c[kCoeffsPerAxis]) {
  int top = 0;  // highest harmonic with a nonzero coefficient (skip the rest: same sums)
  float curvature = 0.0f;
  for (int n = 1; n <= kHarmonicsPerAxis; ++n) {
    const float an = c[2 * n - 1];
    const float bn = c[2 * n];
    if (an != 0.0f || bn != 0.0f) top = n;
    curvature += static_cast<float>(n * n) * sqrtf(an * an + bn * bn);
  }
  float peak = 0.0f;
  for (int k = 0; k < kValidateSamples; ++k) {
    float q = c[0];
    for (int n = 1; n <= top; ++n) {
      const int idx = (n * k) & (kValidateSamples - 1);
      const float s = kValidateSin512[idx];
      const float co = kValidateSin512[(idx + kValidateSamples / 4) & (kValidateSamples - 1)];
      q += c[2 * n - 1] * co + c[2 * n] * s;
    }
    const float m = fabsf(q);
    if (m > peak) peak = m;
  }
  return peak + kCurvatureFactor * curvature;
}

ValidationResult validate_trajectory(const TrajectorySpec& spec, const TrajectoryLimits& lim) {
  ValidationResult r;
  if (spec.unrecorded_half_periods > protocol::UNRECORDED_HALF_PERIODS_MAX) {
    r.code = nack::BAD_PERIODS;
    r.detail_index = 0;
    r.detail_value = static_cast<float>(spec.unrecorded_half_periods);
    return r;
  }
  if (spec.recorded_periods < protocol::RECORDED_PERIODS_MIN ||
      spec.recorded_periods > protocol::RECORDED_PERIODS_MAX) {
    r.code = nack::BAD_PERIODS;
    r.detail_index = 1;
    r.detail_value = static_cast<float>(spec.recorded_periods);
    return r;
  }
  if (!isfinite(spec.frequency_hz)) {
    r.code = nack::NOT_FINITE;
    r.detail_index = -1;
    return r;
  }
  for (int a = 0; a < kAxes; ++a) {
    for (int i = 0; i < kCoeffsPerAxis; ++i) {
      if (!isfinite(spec.coeffs_rad[a][i])) {
        r.code = nack::NOT_FINITE;
        r.detail_index = static_cast<int16_t>(a * kCoeffsPerAxis + i);
        return r;
      }
    }
  }
  const int first_beyond = 1 + 2 * lim.harmonics_capacity;
  for (int a = 0; a < kAxes; ++a) {
    for (int i = first_beyond; i < kCoeffsPerAxis; ++i) {
      if (spec.coeffs_rad[a][i] != 0.0f) {
        r.code = nack::HARMONIC_CAPACITY;
        r.detail_index = static_cast<int16_t>(a * kCoeffsPerAxis + i);
        r.detail_value = spec.coeffs_rad[a][i];
        return r;
      }
    }
  }
  const float axis_limit[kAxes] = {lim.q1_limit_rad, lim.q2_limit_rad};
  for (int a = 0; a < kAxes; ++a) {
    for (int i = 0; i < kCoeffsPerAxis; ++i) {
      if (fabsf(spec.coeffs_rad[a][i]) > axis_limit[a]) {
        r.code = nack::COEFF_BOUND;
        r.detail_index = static_cast<int16_t>(a * kCoeffsPerAxis + i);
        r.detail_value = spec.coeffs_rad[a][i];
        return r;
      }
    }
  }
  if (!(spec.frequency_hz >= lim.freq_min_hz && spec.frequency_hz <= lim.freq_max_hz)) {
    r.code = nack::FREQ_RANGE;
    r.detail_value = spec.frequency_hz;
    return r;
  }
  const uint8_t limit_code[kAxes] = {nack::Q1_LIMIT, nack::Q2_LIMIT};
  for (int a = 0; a < kAxes; ++a) {
    const float bound = whole_period_bound(spec.coeffs_rad[a]);
    if (bound > axis_limit[a]) {
      r.code = limit_code[a];
      r.detail_index = static_cast<int16_t>(a);
      r.detail_value = bound;
      return r;
    }
  }
  return r;
}

}  // namespace flaplab
