// Trajectory validation on arrival (SPEC §6.2 "LOAD_TRAJECTORY validation" and §6.5), loop()
// context, float32.
//
// Rules in this order; the first failure is the answer (NACK code, detail_index, detail_value):
//   BAD_PERIODS        unrecorded_half_periods > 8 or recorded_periods not in 1..8
//                      (index 0: unrecorded_half_periods, 1: recorded_periods; value = the count)
//   NOT_FINITE         frequency (index -1) or a coefficient (index 0..33: q1 0..16, q2 17..33)
//   HARMONIC_CAPACITY  a nonzero coefficient beyond `harmonics_capacity` (index = coefficient)
//   COEFF_BOUND        |coefficient| > that axis' limit (index = coefficient, value = it)
//   FREQ_RANGE         frequency outside [freq_min_hz, freq_max_hz] (value = frequency)
//   Q1_LIMIT/Q2_LIMIT  whole-period peak bound > the axis limit (index = axis, value = bound):
//                      bound = max_k |q(2*pi*k/512)| + h^2/8 * sum_n n^2 * hypot(a_n, b_n),
//                      h = 2*pi/512, harmonic n at sample k from table entry (n*k) mod 512.
#ifndef FLAPLAB_VALIDATE_H
#define FLAPLAB_VALIDATE_H

#include <stdint.h>

#include "trajectory.h"

namespace flaplab {

struct TrajectoryLimits {
  float q1_limit_rad;
  float q2_limit_rad;
  float freq_min_hz;
  float freq_max_hz;
  int harmonics_capacity;  // per axis, <= kHarmonicsPerAxis
};

struct ValidationResult {
  uint8_t code = 0;  // 0 = valid, else the protocol nack code
  int16_t detail_index = -1;
  float detail_value = 0.0f;
};

// The peak bound of one axis (rule 12), rad. coeffs: a0, a1, b1, ..., a8, b8.
float whole_period_bound(const float coeffs_rad[kCoeffsPerAxis]);

ValidationResult validate_trajectory(const TrajectorySpec& spec, const TrajectoryLimits& limits);

}  // namespace flaplab

#endif  // FLAPLAB_VALIDATE_H
