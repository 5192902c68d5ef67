// What a board allows (sent in HELLO): its true loop rate and the hard limits no config may
// exceed (config_fields.h config_invalid_field checks against them).
#ifndef FLAPLAB_BOARD_LIMITS_H
#define FLAPLAB_BOARD_LIMITS_H

namespace flaplab {

struct BoardLimits {
  float loop_rate_hz;
  float q1_hard_limit_rad;
  float q2_hard_limit_rad;
  float effort_max_counts;
};

}  // namespace flaplab

#endif  // FLAPLAB_BOARD_LIMITS_H
