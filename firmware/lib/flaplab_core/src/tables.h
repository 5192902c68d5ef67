// Constant tables of the core (generated into tables.cpp by firmware/tools/gen_tables.py).
#ifndef FLAPLAB_TABLES_H
#define FLAPLAB_TABLES_H

#include <stdint.h>

namespace flaplab {

constexpr int kSinTableBits = 10;  // 1024 entries per turn
constexpr int kSinTableSize = 1 << kSinTableBits;
// round(32767 * sin(2*pi*i/1024)), plus one guard entry (= entry 0) for interpolation.
extern const int16_t kSinQ15[kSinTableSize + 1];

constexpr int kSmoothstepBits = 10;  // 1024 segments over s in [0, 1]
constexpr int kSmoothstepSize = 1 << kSmoothstepBits;
// round(65536 * (10 s^3 - 15 s^4 + 6 s^5)) at s = i/1024, i = 0..1024 (monotone, 0 .. 65536).
extern const uint32_t kSmoothstepQ16[kSmoothstepSize + 1];

constexpr int kValidateSamples = 512;  // SPEC §6.5: K = 512
// sin(2*pi*k/512) in float32; cos(k) = sin(k + 128).
extern const float kValidateSin512[kValidateSamples];

}  // namespace flaplab

#endif  // FLAPLAB_TABLES_H
