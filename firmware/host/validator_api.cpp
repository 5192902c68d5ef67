// See validator_api.h. A thin loop around the core's validate_trajectory / whole_period_bound.
#include "validator_api.h"

#include <string.h>

#include "validate.h"

using flaplab::kCoeffsPerAxis;

extern "C" {

__attribute__((visibility("default"))) size_t flv_coeffs_per_axis(void) {
  return static_cast<size_t>(kCoeffsPerAxis);
}

__attribute__((visibility("default"))) void flv_validate_batch(
    const flv_limits* limits, uint8_t unrecorded_half_periods, uint8_t recorded_periods, size_t n,
    const float* frequency_hz, const float* q1_coeffs, const float* q2_coeffs, uint8_t* code,
    int16_t* detail_index, float* detail_value, float* q1_bound_rad, float* q2_bound_rad) {
  const flaplab::TrajectoryLimits lim{limits->q1_limit_rad, limits->q2_limit_rad,
                                      limits->freq_min_hz, limits->freq_max_hz,
                                      static_cast<int>(limits->harmonics_capacity)};
  for (size_t i = 0; i < n; ++i) {
    flaplab::TrajectorySpec spec;
    spec.frequency_hz = frequency_hz[i];
    spec.unrecorded_half_periods = unrecorded_half_periods;
    spec.recorded_periods = recorded_periods;
    memcpy(spec.coeffs_rad[0], q1_coeffs + i * kCoeffsPerAxis, sizeof spec.coeffs_rad[0]);
    memcpy(spec.coeffs_rad[1], q2_coeffs + i * kCoeffsPerAxis, sizeof spec.coeffs_rad[1]);
    const flaplab::ValidationResult r = flaplab::validate_trajectory(spec, lim);
    if (code) code[i] = r.code;
    if (detail_index) detail_index[i] = r.detail_index;
    if (detail_value) detail_value[i] = r.detail_value;
    if (q1_bound_rad) q1_bound_rad[i] = flaplab::whole_period_bound(spec.coeffs_rad[0]);
    if (q2_bound_rad) q2_bound_rad[i] = flaplab::whole_period_bound(spec.coeffs_rad[1]);
  }
}

}  // extern "C"
