// The fixed-rate side of the core: trajectory slots, episode state machine, PIDF, safety.
//
// tick() runs in the board's timer interrupt. Everything else (the command methods) runs in
// loop() context and must be called with the board's lock held (Core does this), so a command
// always takes effect between two ticks, never half-way: a trajectory slot is fully written
// before it is published by one counter update, and coefficients are never changed while in use.
//
// Episode timeline (SPEC §6.3), in ticks:
//   BLEND  fx.blend_ticks: ref = from + w(s)*(to - from), s = (k+1)/blend_ticks, w quintic
//          smoothstep; `from` is rest, the running trajectory (which keeps running), or the
//          point a stop blend's reference had reached (a START in STOPPING, below).
//   SETTLE trajectory.settle_ticks (unrecorded).
//   RECORD trajectory.record_ticks: phase 0 on the first RECORD tick; integrals, max tracking
//          error, saturation count and telemetry (every telemetry_decimation ticks) cover RECORD.
//   then the result; the next queued trajectory starts at once (chaining), else HOLD (the last
//   trajectory keeps running unrecorded; a newly loaded one starts at once).
// STOP: result ABORTED, queue cleared, STOPPING = blend to rest over blend_ticks, then IDLE.
// In STOPPING (a STOP's, or a soft stop whose faults were cleared) a LOAD queues without
// starting, and a START begins the first queued episode at once: its BLEND goes from the
// reference the stop blend has reached (the last tick's, held as a point), the loop running on
// (no PIDF restart), so the rig need not wait out the stop blend.
// Faults latch a bit, end the episode (FAULTED), clear the queue and, level 1, soft-stop to rest
// in state FAULT with the loop still driving (WATCHDOG, POSITION_LIMIT, TRACKING_LIMIT,
// LOOP_OVERRUN: a healthy loop brings q1 back, gently); level 2 cuts the effort to 0 at once
// (fault::kCutEffort: ESTOP, result ABORTED; ENCODER; RUNAWAY: the loop is not to be trusted).
// CLEAR_FAULTS(mask): with no fault left, FAULT -> IDLE (or STOPPING while the soft-stop blend
// is still running).
// Fault triggers: watchdog (moving states BLEND..HOLD, no valid frame for watchdog_ms),
// |q1| > q1_limit (whenever q1 is controlled), |e| > tracking_limit (BLEND..STOPPING),
// kEncoderFaultTicks consecutive bad encoder frames, a loop overrun reported by the board, and
// RUNAWAY: |q1| beyond the board's hard limit (whenever q1 is controlled), or, while the
// reference is rest or a blend to rest (IDLE, STOPPING, FAULT: after a level-1 fault too), the
// effort saturated at one sign for kRunawayWindowS without a break while |e| grew by
// kRunawayGrowthRad or more and q1 did not speed up the way the loop pushes by
// kRunawayAccelRadS2 (from its travel in the window's two halves): the push has no hold on q1 --
// it drives q1 away (reversed drive), or leaves it stuck or to gravity (a swapped-coil stepper,
// another motor's CRC-valid table). A healthy loop braking a fast swing speeds q1 up its way
// (it decelerates the swing) and is not cut, also when the moving reference of a blend to rest
// makes |e| grow faster. Or saturated for kStallS without a break (a stall); or, while the
// reference is exactly rest (IDLE, FAULT after its soft stop: not during a blend, which starts
// from a running trajectory) and in an open-loop step, q1 travelling faster than config
// runaway_velocity_rad_s over a kRunawayVelocityWindowS window. While a trajectory runs,
// saturation with a growing error is the tracking limit's case (an aggressive trajectory does
// that legitimately), and a runaway is caught in the soft stop that follows.
// Open-loop step (open_loop_step, state STEPPING; the doctor's direction check): the PIDF is off
// and the tick drives a constant effort for a bounded number of ticks (a bad encoder frame holds
// it at zero that tick), then IDLE (PIDF restarted, holding rest). Any fault latched while
// stepping cuts the effort at once (level 2 whatever the fault: FAULT); STOP ends it (IDLE).
// The position limit, the hard limit and the velocity criterion run as at rest; the watchdog
// does not (the step is bounded: OPEN_LOOP_DURATION_MAX_MS).
#ifndef FLAPLAB_CONTROLLER_H
#define FLAPLAB_CONTROLLER_H

#include <stdint.h>

#include "board.h"
#include "config.h"
#include "protocol_enums.h"
#include "pidf.h"
#include "trajectory.h"

namespace flaplab {

constexpr int kQueueCapacity = 2;
constexpr int kKeptResults = 4;
constexpr int kTelemetryRing = 32;  // samples between tick and loop (power of two)
constexpr uint32_t kEncoderFaultTicks = 3;
constexpr float kRunawayWindowS = 0.1f;
constexpr float kRunawayGrowthRad = 0.1f;
// A healthy loop's saturated effort speeds q1 up its way by far more than this (the placeholder
// rig: ~156 rad/s^2 at the 115-count limit, less at most ~68 of gravity; the SIL's soft stops
// after a TRACKING_LIMIT: >= 140), whatever else moves; a motor without a hold on q1 does not.
constexpr float kRunawayAccelRadS2 = 20.0f;
constexpr float kStallS = 2.0f;

// The last open-loop step (DIAG): ticks == 0 until the first.
struct StepOutcome {
  uint8_t status = 0;  // protocol enum result_status
  uint32_t ticks = 0;
  int32_t q1_start_q16 = 0;
  int32_t q1_end_q16 = 0;
};

struct EpisodeResult {
  uint8_t status = 0;
  uint32_t episode_id = 0;
  uint32_t sample_count = 0;
  int64_t sum_abs_u_q8 = 0;
  int64_t sum_u_q8 = 0;
  int64_t sum_u2_q16 = 0;
  int32_t max_tracking_error_q16 = 0;
  uint32_t saturated_ticks = 0;
  uint32_t fault_bits = 0;
  uint32_t episode_ticks = 0;
  uint32_t telemetry_sent = 0;
  uint32_t telemetry_dropped = 0;
};

struct TelemetrySample {
  uint32_t episode_id;
  uint32_t sample_index;
  int32_t q1_q16;
  int32_t q1_ref_q16;
  int32_t q2_cmd_q16;
  int32_t u_q8;
};

// What the last tick did.
struct TickSnapshot {
  int32_t q1_q16 = 0;
  int32_t q1_ref_q16 = 0;
  int32_t q2_ref_q16 = 0;
  int32_t q2_cmd_q16 = 0;
  int32_t u_q8 = 0;
  int32_t error_q16 = 0;
  bool saturated = false;
};

struct Counters {
  uint32_t encoder_errors = 0;
  uint32_t loop_overruns = 0;
  uint32_t telemetry_dropped = 0;
  uint32_t telemetry_sent = 0;
};

// Reply of a command: 0 = ACK; duplicate = ACK with the duplicate flag; else a nack code.
struct CommandReply {
  uint8_t nack = 0;
  bool duplicate = false;
  int16_t detail_index = -1;
  float detail_value = 0.0f;
};

class Controller {
 public:
  // q1_hard_limit_rad: the board's (HELLO); |q1| beyond it latches RUNAWAY. 0: no such check.
  Controller(Board& board, float loop_rate_hz, float q1_hard_limit_rad = 0.0f);

  // Boot state with cfg applied (cfg must be valid).
  void reset(const Config& cfg);
  // SIL_RESTART (loop context, lock held, at rest): the controller as reset(config()) leaves
  // it -- no fault, nothing queued, the PIDF and every filter and detector at their start --
  // keeping what the device must remember across it: the config, the episode ids accepted and
  // the results kept (ids stay increasing, GET_RESULT still answers), the tick count and the
  // counters (telemetry still in the ring is counted dropped).
  void restart();

  // ---- tick context ----
  void tick();
  // The board's ISR saw that a tick was late or missed.
  void note_loop_overrun();

  // ---- loop context, no lock ----
  // Readies the next episode's accumulator for start() so that start() does not zero it with
  // interrupts off (issue 11 §3). Only when IDLE or STOPPING: then no episode runs and the tick
  // never starts one (only start() does), so the tick does not touch the accumulator (a STOP's
  // deferred result was copied in the STOP's own call). Else: does nothing.
  void prepare_start() {
    if ((state_ != state::IDLE && state_ != state::STOPPING) || episode_running_) return;
    acc_ = EpisodeResult();
    acc_zeroed_ = true;
  }

  // ---- loop context, board lock held ----
  // The trajectory is already validated and compiled (outside the lock).
  CommandReply load(const CompiledTrajectory& traj);
  // load() in three steps, so the ~160-byte copy runs with interrupts on: load_check (lock
  // held) answers what load() would without changing anything, and on acceptance names the
  // free slot; load_fill (no lock) writes it (a slot outside the queue, the running trajectory
  // and the blend source: the tick does not read it); load_publish (lock held) publishes it if
  // the queue end is where load_check saw it (then its answer still holds), else does the whole
  // load() (a fault cleared the queue in between).
  struct LoadTicket {
    uint32_t loaded;  // the queue end load_check saw
    int8_t slot;
  };
  CommandReply load_check(uint32_t episode_id, LoadTicket* ticket) const;
  void load_fill(const LoadTicket& ticket, const CompiledTrajectory& traj);
  CommandReply load_publish(const LoadTicket& ticket, const CompiledTrajectory& traj);
  CommandReply start();
  // STOP and ESTOP end a running episode without copying its result (64 bytes) with the lock
  // held (issue 11 §3: interrupts off < 5 us): result_deferred() is then true, and the caller
  // copies it with copy_deferred_result() (no lock: no episode runs, the queue is empty, so the
  // tick touches neither the accumulator nor that kept slot) and publishes it with
  // post_deferred_result() (lock held).
  CommandReply stop();
  CommandReply estop();
  bool result_deferred() const { return result_deferred_; }
  void copy_deferred_result() { kept_[results_posted_ % kKeptResults] = acc_; }
  void post_deferred_result() {
    ++results_posted_;
    result_deferred_ = false;
  }
  CommandReply clear_faults(uint32_t mask);
  CommandReply apply_config(const Config& cfg, const ControlFx& fx);  // BUSY while moving
  CommandReply calib_run();
  // A constant effort u_q8 for `ticks` ticks (>= 1), PIDF off (the caller checked the bounds:
  // SPEC OPEN_LOOP_STEP). FAULT_ACTIVE with any fault latched, BUSY outside IDLE.
  CommandReply open_loop_step(int32_t u_q8, uint32_t ticks);
  const StepOutcome& step_outcome() const { return step_; }
  // The board's q1 jumped by design (a new calibration table re-zeroes it): the runaway checks
  // begin afresh, so the jump is not counted as travel.
  void q1_restarted();
  void host_frame_received() { last_rx_tick_ = tick_count_; }
  // The result of that episode while it is kept: *n is its number for posted_result().
  bool result_number(uint32_t episode_id, uint32_t* n) const;
  // Latch faults from loop context (e.g. NO_CALIBRATION at boot).
  void latch_from_loop(uint32_t bits) { latch(bits, 0); }

  // Events for the loop (read under lock).
  uint32_t results_posted() const { return results_posted_; }
  // Result number n (n < results_posted()). May be read WITHOUT the lock (a 64-byte copy): the
  // tick writes a kept result only when it posts a newer one, n + kKeptResults, so a copy made
  // outside the lock is whole if, checked under the lock afterwards, result_kept(n) still holds.
  const EpisodeResult& posted_result(uint32_t n) const { return kept_[n % kKeptResults]; }
  bool result_kept(uint32_t n) const {
    return results_posted_ - n - 1u < static_cast<uint32_t>(kKeptResults);
  }
  uint32_t take_new_faults(int32_t* detail_q16) {
    const uint32_t f = new_faults_;
    new_faults_ = 0;
    *detail_q16 = fault_detail_q16_;
    return f;
  }
  bool calib_done_pending(CalibOutcome* out) {
    if (!calib_done_pending_) return false;
    calib_done_pending_ = false;
    *out = calib_outcome_;
    return true;
  }
  bool telemetry_pop(TelemetrySample* out);
  uint32_t telemetry_pending() const { return tel_head_ - tel_tail_; }

  // ---- state (any context; read under lock from loop) ----
  uint8_t state() const { return state_; }
  uint32_t faults() const { return faults_; }
  uint32_t queued() const { return loaded_ - started_; }
  bool moving() const;
  uint32_t active_episode_id() const { return episode_running_ ? acc_.episode_id : 0; }
  uint32_t last_result_episode_id() const {
    return results_posted_ ? kept_[(results_posted_ - 1) % kKeptResults].episode_id : 0;
  }
  uint32_t tick_count() const { return tick_count_; }
  // A level-2 fault cut the effort (FAULT): the loop drives nothing until the fault is cleared.
  bool effort_cut() const { return effort_cut_; }
  const TickSnapshot& last() const { return snap_; }
  const Counters& counters() const { return counters_; }
  const Config& config() const { return cfg_; }
  const ControlFx& control_fx() const { return fx_; }
  float loop_rate_hz() const { return rate_hz_; }

 private:
  // What a blend blends from. kPoint: the episode's start point (point_q1/q2_q16_): rest (0,
  // 0), or the reference a stop blend had reached when a START in STOPPING began the episode
  // from it; kMix's a < 0 stands for that point too. (8 bytes: a Source is copied with the
  // board's lock held; the point is the controller's, set by start().)
  enum SourceKind : uint8_t { kPoint, kTraj, kMix };
  struct Source {
    SourceKind kind = kPoint;
    int8_t a = -1;
    int8_t b = -1;
    int32_t w_q16 = 0;  // kMix: frozen weight of b
  };
  struct Slot {
    CompiledTrajectory traj;
    uint32_t phase_bam = 0;
  };

  void eval_slot(int8_t slot, int32_t* q1, int32_t* q2);
  void eval_source(const Source& s, int32_t* q1, int32_t* q2);
  [[gnu::always_inline]] inline Source current_source() const;
  void start_next(bool from_running);
  // Inlined: STOP and ESTOP run them with interrupts off (each call ~15 cycles more).
  [[gnu::always_inline]] inline void finish_episode(uint8_t status);
  [[gnu::always_inline]] inline void begin_rest_blend(uint8_t new_state);
  void latch(uint32_t bits, int32_t detail_q16);
  void abort_calibration();
  const EpisodeResult* kept_result(uint32_t episode_id) const;  // nullptr: not kept
  int32_t blend_weight_q16(uint32_t k) const;

  // The steps of tick(), in the order it runs them. Defined in controller.cpp and used only
  // there, always inlined: the tick costs what it did as one function (`make bench`).
  [[gnu::always_inline]] inline void calibration_step();
  [[gnu::always_inline]] inline void latch_tick_faults(bool enc_ok, int32_t y_q16);
  [[gnu::always_inline]] inline void reference(int32_t* r1_q16, int32_t* r2_q16);
  [[gnu::always_inline]] inline void limit_q2(int32_t r2_q16);
  [[gnu::always_inline]] inline void accumulate_integrals(const PidfOut& o);
  [[gnu::always_inline]] inline void sample_telemetry(int32_t y_q16, int32_t r1_q16, int32_t u_q8);
  [[gnu::always_inline]] inline void check_limits(int32_t y_q16, int32_t error_q16);
  [[gnu::always_inline]] inline void check_runaway(int32_t y_q16, const PidfOut& o);
  [[gnu::always_inline]] inline void advance_timeline();
  [[gnu::always_inline]] inline void check_velocity(int32_t y_q16);
  void step_tick(bool enc_ok, int32_t y_q16);  // the tick in STEPPING (not the hot path)

  // Layout: the tick's scalars first, at small offsets from `this` (a Cortex-M0+ load or store
  // reaches 31 bytes / 124 bytes with an immediate; beyond that each access needs an extra
  // instruction or a literal from flash: `make bench`), the big arrays and loop-only state last.
  Board* board_;
  uint8_t state_ = state::IDLE;
  bool effort_cut_ = false;
  bool rest_blend_ = false;  // STOPPING / soft FAULT: blending from_ -> rest
  int8_t cur_ = -1;
  bool episode_running_ = false;
  bool overrun_pending_ = false;
  bool acc_zeroed_ = false;         // prepare_start() zeroed acc_ (IDLE): start() need not
  bool defer_result_ = false;       // stop()/estop(): finish_episode leaves the copy to the loop
  bool saturated_push_up_ = false;  // the runaway window's push: the effort > 0
  uint32_t tick_count_ = 0;
  uint32_t last_rx_tick_ = 0;
  uint32_t phase_k_ = 0;  // ticks done in the current BLEND/SETTLE/RECORD phase
  uint32_t rest_k_ = 0;
  int32_t q2_cmd_q16_ = 0;
  uint32_t faults_ = 0;
  uint32_t limit_pending_ = 0;
  int32_t limit_detail_q16_ = 0;
  uint32_t enc_bad_run_ = 0;
  uint32_t tel_countdown_ = 0;
  uint32_t tel_head_ = 0;
  uint32_t tel_tail_ = 0;
  uint32_t loaded_ = 0;
  uint32_t started_ = 0;
  int32_t q1_hard_limit_q16_;              // RUNAWAY beyond it (INT32_MAX: none)
  uint32_t saturated_run_ticks_ = 0;       // ticks saturated in a row (this window)
  uint32_t stall_ticks_ = 0;               // ticks saturated in a row (rest-ward states)
  uint32_t velocity_ticks_ = 0;            // ticks into the velocity window (0: none begun)
  int32_t velocity_start_q16_ = 0;         // q1 when it began
  uint32_t runaway_window_ticks_;          // kRunawayWindowS in ticks (constructor)
  int32_t runaway_growth_q16_;             // kRunawayGrowthRad, q16
  uint32_t stall_window_ticks_;            // kStallS in ticks (constructor)
  int32_t runaway_speed_up_q16_;           // kRunawayAccelRadS2 over a half window, q16
  int32_t saturated_start_q16_ = 0;        // q1 when the window began
  int32_t saturated_start_error_q16_ = 0;  // |e| then
  int32_t saturated_mid_along_q16_ = 0;    // q1's travel along the push half-way through it
  int32_t point_q1_q16_ = 0;               // kPoint: where the episode's BLEND starts (start())
  int32_t point_q2_q16_ = 0;
  Source from_;
  TickSnapshot snap_;
  Pidf pid_;
  ControlFx fx_{};
  Counters counters_;
  float rate_hz_;
  uint32_t new_faults_ = 0;
  int32_t fault_detail_q16_ = 0;
  uint32_t results_posted_ = 0;
  bool result_deferred_ = false;  // acc_ is a finished result not yet copied and posted
  bool any_accepted_ = false;
  bool calib_done_pending_ = false;
  uint32_t highest_accepted_ = 0;
  int32_t step_u_q8_ = 0;
  uint32_t step_ticks_total_ = 0;
  StepOutcome step_;  // the running or last open-loop step
  CalibOutcome calib_outcome_{};
  EpisodeResult acc_;
  Slot slots_[kQueueCapacity + 2];
  EpisodeResult kept_[kKeptResults];
  TelemetrySample tel_[kTelemetryRing];
  Config cfg_;
};

}  // namespace flaplab

#endif  // FLAPLAB_CONTROLLER_H
