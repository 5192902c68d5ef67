// The protocol enums the control code uses, as plain integers, taken from the generated
// protocol_schema.h (so the values exist once: protocol/messages.toml).
#ifndef FLAPLAB_PROTOCOL_ENUMS_H
#define FLAPLAB_PROTOCOL_ENUMS_H

#include <stdint.h>

#include "protocol/protocol_schema.h"

namespace flaplab {

namespace nack {
#define FLAPLAB_NACK(name) constexpr uint8_t name = static_cast<uint8_t>(protocol::NackCode::name)
FLAPLAB_NACK(BAD_LENGTH);
FLAPLAB_NACK(UNKNOWN_TYPE);
FLAPLAB_NACK(BAD_VERSION);
FLAPLAB_NACK(BUSY);
FLAPLAB_NACK(FAULT_ACTIVE);
FLAPLAB_NACK(NOT_FINITE);
FLAPLAB_NACK(COEFF_BOUND);
FLAPLAB_NACK(FREQ_RANGE);
FLAPLAB_NACK(Q1_LIMIT);
FLAPLAB_NACK(Q2_LIMIT);
FLAPLAB_NACK(QUEUE_FULL);
FLAPLAB_NACK(EPISODE_STALE);
FLAPLAB_NACK(NOTHING_LOADED);
FLAPLAB_NACK(UNKNOWN_EPISODE);
FLAPLAB_NACK(BAD_VALUE);
FLAPLAB_NACK(CALIB_INVALID);
FLAPLAB_NACK(CALIB_SEQUENCE);
FLAPLAB_NACK(UNSUPPORTED);
FLAPLAB_NACK(BAD_PERIODS);
FLAPLAB_NACK(HARMONIC_CAPACITY);
#undef FLAPLAB_NACK
}  // namespace nack

namespace state {
#define FLAPLAB_STATE(name) constexpr uint8_t name = static_cast<uint8_t>(protocol::State::name)
FLAPLAB_STATE(IDLE);
FLAPLAB_STATE(BLEND);
FLAPLAB_STATE(SETTLE);
FLAPLAB_STATE(RECORD);
FLAPLAB_STATE(HOLD);
FLAPLAB_STATE(STOPPING);
FLAPLAB_STATE(FAULT);
FLAPLAB_STATE(CALIBRATING);
FLAPLAB_STATE(STEPPING);
#undef FLAPLAB_STATE
// Controller::tick() tells the rare states (the board drives, or a bounded step) from the rest
// with one compare: they are the highest (keep them last in messages.toml).
static_assert(CALIBRATING + 1 == STEPPING, "CALIBRATING and STEPPING are the last states");
}  // namespace state

namespace fault {  // masks of the sticky fault word
#define FLAPLAB_FAULT(name) constexpr uint32_t name = protocol::fault_mask(protocol::FaultBit::name)
FLAPLAB_FAULT(ESTOP);
FLAPLAB_FAULT(WATCHDOG);
FLAPLAB_FAULT(POSITION_LIMIT);
FLAPLAB_FAULT(TRACKING_LIMIT);
FLAPLAB_FAULT(ENCODER);
FLAPLAB_FAULT(LOOP_OVERRUN);
FLAPLAB_FAULT(NO_CALIBRATION);
FLAPLAB_FAULT(INTERNAL);
FLAPLAB_FAULT(RUNAWAY);
#undef FLAPLAB_FAULT
// These cut the effort to 0 at once (SPEC 6.4, level 2); the others soft-stop to rest.
constexpr uint32_t kCutEffort = ESTOP | ENCODER | RUNAWAY;
}  // namespace fault

namespace result_status {
constexpr uint8_t COMPLETE = static_cast<uint8_t>(protocol::ResultStatus::COMPLETE);
constexpr uint8_t ABORTED = static_cast<uint8_t>(protocol::ResultStatus::ABORTED);
constexpr uint8_t FAULTED = static_cast<uint8_t>(protocol::ResultStatus::FAULTED);
}  // namespace result_status

namespace calib_result {
constexpr uint8_t OK = static_cast<uint8_t>(protocol::CalibResult::OK);
constexpr uint8_t DIRECTION = static_cast<uint8_t>(protocol::CalibResult::DIRECTION);
constexpr uint8_t INVALID = static_cast<uint8_t>(protocol::CalibResult::INVALID);
constexpr uint8_t ABORTED = static_cast<uint8_t>(protocol::CalibResult::ABORTED);
}  // namespace calib_result

}  // namespace flaplab

#endif  // FLAPLAB_PROTOCOL_ENUMS_H
