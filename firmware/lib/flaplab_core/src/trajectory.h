// Fourier trajectories: the wire form, its fixed-point compiled form, and the tick's evaluator.
//
// Wire form (LOAD_TRAJECTORY), per axis, rad: c[0] = a0, c[2n-1] = a_n, c[2n] = b_n, n = 1..8, of
//   q(t) = a0 + sum_n a_n cos(n*theta) + b_n sin(n*theta),   theta = 2*pi*f*t (one shared f).
// Compiled form (made in loop() context, floats allowed there): each harmonic as amplitude and
// phase, a_n cos x + b_n sin x = R_n sin(x + psi_n), R_n = hypot(a_n, b_n), psi_n = pi/2 -
// atan2(b_n, a_n), so the tick does one table sine and one multiply per harmonic.
// Evaluator (tick context): integer only. theta is a uint32 phase accumulator (2^32 = one period);
// harmonic n's angle is n*theta by wrapping uint32 arithmetic (exact modulo one period).
// Accuracy against the double-precision formula: |error| <= 2e-5 * (|a0| + sum_n R_n) + 1e-5 rad.
#ifndef FLAPLAB_TRAJECTORY_H
#define FLAPLAB_TRAJECTORY_H

#include <stdint.h>

#include "protocol/protocol_schema.h"

namespace flaplab {

// Wire and firmware capacity: the schema's (messages.toml [constants]).
constexpr int kHarmonicsPerAxis = static_cast<int>(protocol::MAX_HARMONICS);
constexpr int kCoeffsPerAxis = static_cast<int>(protocol::COEFFS_PER_AXIS);
static_assert(kCoeffsPerAxis == 1 + 2 * kHarmonicsPerAxis, "a0, then a_n and b_n per harmonic");
constexpr int kAxes = 2;

// LOAD_TRAJECTORY as it arrived (wire units).
struct TrajectorySpec {
  uint32_t episode_id = 0;
  float frequency_hz = 1.0f;
  uint8_t unrecorded_half_periods = 1;
  uint8_t recorded_periods = 1;
  float coeffs_rad[kAxes][kCoeffsPerAxis] = {};
};

struct AxisFx {
  int32_t dc_q24 = 0;
  int32_t amp_q24[kHarmonicsPerAxis] = {};     // R_n, scaled by 32768/32767 (the table's unit)
  uint32_t phase_bam[kHarmonicsPerAxis] = {};  // psi_n
  uint8_t harmonics = 0;                       // highest n with R_n != 0 (the loop count)
};

// A validated trajectory ready for the tick. Timeline (SPEC §6.3) in ticks.
struct CompiledTrajectory {
  uint32_t episode_id = 0;
  AxisFx axis[kAxes];
  uint32_t period_ticks = 0;   // round(loop_rate_hz / frequency_hz)
  uint32_t phase_inc_bam = 0;  // round(2^32 / period_ticks)
  uint32_t settle_ticks = 0;   // round(unrecorded_half_periods * period_ticks / 2), half up
  uint32_t record_ticks = 0;   // recorded_periods * period_ticks
};

// Loop context. spec must be valid (validate_trajectory == 0). loop_rate_hz > 0.
void compile_trajectory(const TrajectorySpec& spec, float loop_rate_hz, CompiledTrajectory* out);

// Tick context: the axis value at phase theta, rad_q16 (rounded).
inline int32_t evaluate_axis_q16(const AxisFx& ax, uint32_t theta_bam);

// The rest reference as a trajectory: all zero.
inline bool axis_is_zero(const AxisFx& ax) {
  return ax.harmonics == 0 && ax.dc_q24 == 0;
}

}  // namespace flaplab

#include "fixed_point.h"

namespace flaplab {

inline int32_t evaluate_axis_q16(const AxisFx& ax, uint32_t theta_bam) {
  int32_t acc = ax.dc_q24;
  uint32_t angle = theta_bam;
  const int n = ax.harmonics;
  for (int i = 0; i < n; ++i) {
    acc += mul_q15(ax.amp_q24[i], sin_q15(angle + ax.phase_bam[i]));
    angle += theta_bam;
  }
  return (acc + 128) >> 8;
}

}  // namespace flaplab

#endif  // FLAPLAB_TRAJECTORY_H
