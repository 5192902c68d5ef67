// Fixed-point formats and the primitives of the tick (no float, no division, no 64-bit divide).
//
// Formats (the suffix of a name says which one a value is in):
//   *_q16    rad or counts x 2^16 in int32 (angles: +-32768 rad range, 1.5e-5 rad resolution)
//   *_q24    rad x 2^24 in int32 (trajectory coefficients and the evaluator's accumulator)
//   *_q8     driver counts x 2^8 in int32 (the effort u; EPISODE_RESULT sums are in these units)
//   *_bam    binary angle in uint32, 2^32 = one turn (phase accumulators, sine lookups)
//   unit_q15 a value in [-1, 1] x 32767 (sine outputs)
// Signed right shifts are arithmetic (floor), as on every compiler this builds with (GCC, Clang).
#ifndef FLAPLAB_FIXED_POINT_H
#define FLAPLAB_FIXED_POINT_H

#include <stdint.h>

#include "tables.h"

namespace flaplab {

// sin of a binary angle, unit_q15, by linear interpolation in the 1024-entry table.
// Error against 32767*sin: < 1.2 LSB (table rounding 0.5 + interpolation 0.16 + floor 1).
// Always inlined: the tick calls it once per harmonic per axis and source (up to 28 times in a
// chained blend of 7 harmonics), and the call's cost (~15 cycles on Cortex-M0+ with its flash
// wait state) was ~a third of it (`make bench`).
[[gnu::always_inline]] inline int32_t sin_q15(uint32_t angle_bam) {
  const uint32_t i = angle_bam >> (32 - kSinTableBits);
  const int32_t frac = static_cast<int32_t>((angle_bam >> (32 - kSinTableBits - 15)) & 0x7FFFu);
  const int32_t s0 = kSinQ15[i];
  const int32_t s1 = kSinQ15[i + 1];
  return s0 + (((s1 - s0) * frac) >> 15);
}

inline int32_t cos_q15(uint32_t angle_bam) {
  return sin_q15(angle_bam + 0x40000000u);
}

// (a * s) / 32768 for |a| < 2^30 and |s| <= 32767, in 32-bit arithmetic (two multiplies).
inline int32_t mul_q15(int32_t a, int32_t s) {
  const int32_t hi = a >> 15;
  const int32_t lo = a & 0x7FFF;
  return hi * s + ((lo * s) >> 15);
}

// rad_q16 -> binary angle (mod one turn): x * 2^32 / (2*pi*2^16) = x * 10430.3783505, wrapping.
inline uint32_t rad_q16_to_bam(int32_t x_q16) {
  const uint32_t whole = static_cast<uint32_t>(x_q16) * 10430u;
  const uint32_t frac = static_cast<uint32_t>((x_q16 * 97) >> 8);  // 0.37835 ~ 97/256; |x|<2^23
  return whole + frac;
}

inline int32_t clamp_i32(int32_t v, int32_t lo, int32_t hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}
inline int64_t clamp_i64(int64_t v, int64_t lo, int64_t hi) {
  return v < lo ? lo : (v > hi ? hi : v);
}
inline int32_t abs_i32(int32_t v) {
  return v < 0 ? -v : v;
}

// Quintic smoothstep w(s) = 10 s^3 - 15 s^4 + 6 s^5 for s in [0, 1] (s_q20 in 0..2^20), result
// in q16 (0..65536): the 1025-entry table, linearly interpolated, so w is monotone; w(0) = 0,
// w(1) = 65536 exactly; w'(0) = w'(1) = w''(0) = w''(1) = 0 (within the table's resolution).
inline int32_t smoothstep5_q16(uint32_t s_q20) {
  if (s_q20 >= (1u << 20)) return 65536;
  const uint32_t i = s_q20 >> (20 - kSmoothstepBits);
  const uint32_t frac = s_q20 & ((1u << (20 - kSmoothstepBits)) - 1u);
  const uint32_t w0 = kSmoothstepQ16[i];
  const uint32_t w1 = kSmoothstepQ16[i + 1];
  return static_cast<int32_t>(w0 + (((w1 - w0) * frac) >> (20 - kSmoothstepBits)));
}

// from + w * (to - from), w in q16 (0..65536), exact to 1 LSB for |to - from| < 2^31.
[[gnu::always_inline]] inline int32_t lerp_q16(int32_t from, int32_t to, int32_t w_q16) {
  const int32_t d = to - from;
  const int32_t hi = d >> 16;
  const uint32_t lo = static_cast<uint32_t>(d) & 0xFFFFu;
  return from + hi * w_q16 + static_cast<int32_t>((lo * static_cast<uint32_t>(w_q16)) >> 16);
}

}  // namespace flaplab

#endif  // FLAPLAB_FIXED_POINT_H
