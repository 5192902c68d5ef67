// The core's trajectory validator for the host: the C ABI of `libflaplab_validator.so`.
//
// The host decides whether an action is out of bounds by asking the very code the firmware runs
// on LOAD_TRAJECTORY (firmware/lib/flaplab_core/src/validate.cpp, built natively, float32 as on
// the board), so "decided exactly as the firmware decides" holds by construction: there is no
// second implementation to drift from it. The library holds validate.cpp and the tables it reads,
// nothing else (no device, no state, no heap); every call is independent and thread-safe.
#ifndef FLAPLAB_VALIDATOR_API_H
#define FLAPLAB_VALIDATOR_API_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

// The device limits a trajectory is judged against (the config and HELLO values the device
// holds). A limit of +inf switches its rule off (e.g. an axis the host does not protect).
typedef struct {
  float q1_limit_rad;          // config q1_limit_rad: |coefficient| and whole-period bound of q1
  float q2_limit_rad;          // config q2_limit_rad: the same for q2
  float freq_min_hz;           // HELLO freq_min_hz
  float freq_max_hz;           // HELLO freq_max_hz
  int32_t harmonics_capacity;  // HELLO harmonics_per_axis (<= 8)
} flv_limits;

// Number of coefficients per axis in every array below (a0, a1, b1, ..., a8, b8): 17.
size_t flv_coeffs_per_axis(void);

// Judge n trajectories, each with the same episode timing. frequency_hz[n]; q1_coeffs and
// q2_coeffs: n x 17 floats, rad, row-major. Per trajectory i:
//   code[i]          0 = the device accepts it, else the NACK code of the first rule it breaks
//                    (validate.h gives the rules and their order)
//   detail_index[i], detail_value[i]   the NACK's detail fields (as the device would send them)
//   q1_bound_rad[i], q2_bound_rad[i]   each axis' whole-period peak bound (rule 12, float32),
//                    computed whatever the verdict (not finite when the trajectory is not)
// Any output pointer may be NULL.
void flv_validate_batch(const flv_limits* limits, uint8_t unrecorded_half_periods,
                        uint8_t recorded_periods, size_t n, const float* frequency_hz,
                        const float* q1_coeffs, const float* q2_coeffs, uint8_t* code,
                        int16_t* detail_index, float* detail_value, float* q1_bound_rad,
                        float* q2_bound_rad);

#ifdef __cplusplus
}
#endif

#endif  // FLAPLAB_VALIDATOR_API_H
