// PIDF on q1 with gravity compensation, in fixed point (tick context; no float, no division).
//
// Difference equations, per tick k (dt = 1 / loop rate; every term in counts):
//   e_k   = r_k - y_k
//   P_k   = kp * e_k
//   I_k   = clamp(I_{k-1} + ki * dt * e_k, +-integral_limit)
//   x_k   = clamp(-kd * (y_k - y_{k-1}) / dt, +-16384)        derivative on the measurement
//   D_k   = D_{k-1} + alpha * (x_k - D_{k-1}),  alpha = 1 - exp(-2 pi d_cutoff_hz dt)
//   G_k   = gravity_gain * sin(y_k)
//   v_k   = P_k + I_k + D_k + G_k;  u_k = clamp(v_k, +-effort_limit), saturated if |v_k| > limit
// In the formats of config.h ControlFx: P, I, D, G in counts q16 (products by 64-bit multiply,
// then >> 16), u in counts q8 = floor(v_q16 / 256). On the first tick after reset y_{k-1} = y_k.
#ifndef FLAPLAB_PIDF_H
#define FLAPLAB_PIDF_H

#include <stdint.h>

#include "config.h"
#include "fixed_point.h"

namespace flaplab {

struct PidfOut {
  int32_t u_q8;
  int32_t error_q16;
  bool saturated;
};

class Pidf {
 public:
  void reset() {
    integral_q16_ = 0;
    d_q16_ = 0;
    primed_ = false;
  }

  PidfOut step(const ControlFx& g, int32_t ref_q16, int32_t meas_q16) {
    const int32_t e = ref_q16 - meas_q16;
    if (!primed_) {
      y_prev_q16_ = meas_q16;
      primed_ = true;
    }
    const int64_t p = (static_cast<int64_t>(g.kp_q16) * e) >> 16;
    int64_t i = integral_q16_ + ((static_cast<int64_t>(g.ki_dt_q16) * e) >> 16);
    i = clamp_i64(i, -g.integral_limit_q16, g.integral_limit_q16);
    integral_q16_ = static_cast<int32_t>(i);
    const int32_t dy = meas_q16 - y_prev_q16_;
    y_prev_q16_ = meas_q16;
    const int64_t x64 = -((static_cast<int64_t>(g.kd_rate_q8) * dy) >> 8);
    const int32_t x = static_cast<int32_t>(clamp_i64(x64, -kDInputLimitQ16, kDInputLimitQ16));
    d_q16_ += static_cast<int32_t>(
        (static_cast<int64_t>(g.d_alpha_q16) * (static_cast<int64_t>(x) - d_q16_)) >> 16);
    const int32_t gcomp = mul_q15(g.gravity_gain_q16, sin_q15(rad_q16_to_bam(meas_q16)));
    const int64_t v_q16 = p + integral_q16_ + d_q16_ + gcomp;
    const int64_t v_q8 = v_q16 >> 8;
    PidfOut out;
    out.error_q16 = e;
    out.saturated = v_q8 > g.effort_limit_q8 || v_q8 < -g.effort_limit_q8;
    out.u_q8 = static_cast<int32_t>(clamp_i64(v_q8, -g.effort_limit_q8, g.effort_limit_q8));
    return out;
  }

  int32_t integral_q16() const { return integral_q16_; }
  int32_t derivative_q16() const { return d_q16_; }

  static constexpr int32_t kDInputLimitQ16 = 16384 << 16;

 private:
  int32_t integral_q16_ = 0;
  int32_t d_q16_ = 0;
  int32_t y_prev_q16_ = 0;
  bool primed_ = false;
};

}  // namespace flaplab

#endif  // FLAPLAB_PIDF_H
