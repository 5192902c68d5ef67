#include "controller.h"

namespace flaplab {

namespace {
// The effort sums of EPISODE_RESULT accumulate the PIDF's effort u_q8, whose scale is the
// effort limit's (config_scale), and its square.
using WireResult = protocol::EpisodeResult;
static_assert(static_cast<float>(WireResult::sum_abs_u_q8_scale) ==
                      config_scale::effort_limit_counts &&
                  WireResult::sum_u_q8_scale == WireResult::sum_abs_u_q8_scale &&
                  WireResult::sum_u2_q16_scale ==
                      WireResult::sum_abs_u_q8_scale * WireResult::sum_abs_u_q8_scale,
              "EPISODE_RESULT's sums are in the tick's effort fixed point");

constexpr int kSlots = kQueueCapacity + 2;
inline int8_t slot_of(uint32_t n) {
  return static_cast<int8_t>(n % kSlots);
}
}  // namespace

Controller::Controller(Board& board, float loop_rate_hz, float q1_hard_limit_rad)
    : board_(&board), rate_hz_(loop_rate_hz) {
  const float hard = q1_hard_limit_rad * 65536.0f;
  q1_hard_limit_q16_ = hard > 0.0f && hard < 2.0e9f ? static_cast<int32_t>(hard) : INT32_MAX;
  const float window = kRunawayWindowS * loop_rate_hz + 0.5f;
  runaway_window_ticks_ = window < 1.0f ? 1u : static_cast<uint32_t>(window);
  runaway_growth_q16_ = static_cast<int32_t>(kRunawayGrowthRad * 65536.0f + 0.5f);
  // a * t^2 over the half window t (its ticks / the rate), q16 rad
  const float half_s = static_cast<float>(runaway_window_ticks_ / 2u) / loop_rate_hz;
  runaway_speed_up_q16_ = static_cast<int32_t>(kRunawayAccelRadS2 * half_s * half_s * 65536.0f);
  const float stall = kStallS * loop_rate_hz + 0.5f;
  stall_window_ticks_ = stall < 2.0f ? 2u : static_cast<uint32_t>(stall);
}

void Controller::reset(const Config& cfg) {
  const int32_t hard_q16 = q1_hard_limit_q16_;
  *this = Controller(*board_, rate_hz_);
  q1_hard_limit_q16_ = hard_q16;
  cfg_ = cfg;
  fx_ = make_control_fx(cfg, rate_hz_);
}

void Controller::restart() {
  const Config cfg = cfg_;
  const uint32_t ticks = tick_count_;
  Counters counters = counters_;
  counters.telemetry_dropped += tel_head_ - tel_tail_;
  const uint32_t posted = results_posted_;
  const bool any = any_accepted_;
  const uint32_t highest = highest_accepted_;
  EpisodeResult kept[kKeptResults];
  for (int i = 0; i < kKeptResults; ++i) kept[i] = kept_[i];
  reset(cfg);
  tick_count_ = ticks;
  last_rx_tick_ = ticks;
  counters_ = counters;
  results_posted_ = posted;
  any_accepted_ = any;
  highest_accepted_ = highest;
  for (int i = 0; i < kKeptResults; ++i) kept_[i] = kept[i];
}

bool Controller::moving() const {
  return protocol::is_moving(static_cast<protocol::State>(state_));
}

int32_t Controller::blend_weight_q16(uint32_t k) const {
  // s = (k + 1) / blend_ticks, without division: blend_inv = round(2^31 / blend_ticks), so
  // (k + 1) * blend_inv is s in q31 (< 2^32 for k < blend_ticks); >> 11 gives q20.
  if (k + 1u >= fx_.blend_ticks) return 65536;
  return smoothstep5_q16(((k + 1u) * fx_.blend_inv) >> 11);
}

void Controller::eval_slot(int8_t slot, int32_t* q1, int32_t* q2) {
  Slot& s = slots_[slot];
  *q1 = evaluate_axis_q16(s.traj.axis[0], s.phase_bam);
  *q2 = evaluate_axis_q16(s.traj.axis[1], s.phase_bam);
  s.phase_bam += s.traj.phase_inc_bam;
}

void Controller::eval_source(const Source& src, int32_t* q1, int32_t* q2) {
  switch (src.kind) {
    case kTraj:
      eval_slot(src.a, q1, q2);
      return;
    case kMix: {
      int32_t a1 = point_q1_q16_, a2 = point_q2_q16_, b1, b2;
      if (src.a >= 0) eval_slot(src.a, &a1, &a2);
      eval_slot(src.b, &b1, &b2);
      *q1 = lerp_q16(a1, b1, src.w_q16);
      *q2 = lerp_q16(a2, b2, src.w_q16);
      return;
    }
    case kPoint:
    default:
      *q1 = point_q1_q16_;
      *q2 = point_q2_q16_;
      return;
  }
}

// The reference as it is now, as a source that can be blended from (rest blends, faults).
Controller::Source Controller::current_source() const {
  Source s;
  if (rest_blend_) {
    // Already blending to rest: keep that blend (caller keeps from_ and rest_k_).
    return from_;
  }
  switch (state_) {
    case state::BLEND:
      s.kind = kMix;  // from (the start point: a = -1, or the previous trajectory) -> cur
      s.a = from_.kind == kTraj ? from_.a : static_cast<int8_t>(-1);
      s.b = cur_;
      s.w_q16 = phase_k_ == 0 ? 0 : blend_weight_q16(phase_k_ - 1);
      return s;
    case state::SETTLE:
    case state::RECORD:
    case state::HOLD:
      s.kind = kTraj;
      s.a = cur_;
      return s;
    default:
      return s;  // rest
  }
}

void Controller::start_next(bool from_running) {
  const int8_t slot = slot_of(started_);
  ++started_;
  Slot& s = slots_[slot];
  const uint32_t lead = fx_.blend_ticks + s.traj.settle_ticks;
  s.phase_bam = 0u - lead * s.traj.phase_inc_bam;  // phase 0 at the first RECORD tick
  from_ = Source();
  if (from_running && cur_ >= 0) {
    from_.kind = kTraj;
    from_.a = cur_;
  }
  cur_ = slot;
  state_ = state::BLEND;
  phase_k_ = 0;
  rest_blend_ = false;
  episode_running_ = true;
  if (!acc_zeroed_) acc_ = EpisodeResult();
  acc_zeroed_ = false;
  acc_.episode_id = s.traj.episode_id;
}

void Controller::finish_episode(uint8_t status) {
  if (!episode_running_) return;
  episode_running_ = false;
  acc_.status = status;
  acc_.fault_bits = faults_;
  if (defer_result_) {  // a loop command: the caller copies it outside the lock
    result_deferred_ = true;
    return;
  }
  kept_[results_posted_ % kKeptResults] = acc_;
  ++results_posted_;
}

void Controller::begin_rest_blend(uint8_t new_state) {
  if (!rest_blend_) {
    from_ = current_source();
    rest_blend_ = true;
    rest_k_ = 0;
  }
  state_ = new_state;
}

// The board stops the run; CALIB_DONE(ABORTED) is posted; the device is IDLE (latch() then
// moves it to FAULT when a fault caused the abort).
void Controller::abort_calibration() {
  if (Calibrator* cal = board_->calibrator()) cal->calib_abort();
  calib_outcome_ = CalibOutcome{calib_result::ABORTED, 0, 0.0f};
  calib_done_pending_ = true;
  state_ = state::IDLE;
}

const EpisodeResult* Controller::kept_result(uint32_t episode_id) const {
  const uint32_t kept = results_posted_ < kKeptResults ? results_posted_ : kKeptResults;
  for (uint32_t i = 0; i < kept; ++i) {
    const EpisodeResult& e = kept_[(results_posted_ - 1 - i) % kKeptResults];
    if (e.episode_id == episode_id) return &e;
  }
  return nullptr;
}

void Controller::latch(uint32_t bits, int32_t detail_q16) {
  const uint32_t fresh = bits & ~faults_;
  faults_ |= bits;
  if (fresh) {
    new_faults_ |= fresh;
    fault_detail_q16_ = detail_q16;
  }
  if (state_ == state::CALIBRATING) abort_calibration();
  const bool stepping = state_ == state::STEPPING;  // any fault cuts an open-loop step
  const uint8_t ended = (bits & fault::ESTOP) ? result_status::ABORTED : result_status::FAULTED;
  if (stepping) step_.status = ended;
  finish_episode(ended);
  loaded_ = started_;  // the queue is cleared
  if ((bits & fault::kCutEffort) || stepping) {
    effort_cut_ = true;
    saturated_run_ticks_ = 0;
    stall_ticks_ = 0;
    velocity_ticks_ = 0;  // the checks begin afresh when the current is back
    rest_blend_ = false;
    from_ = Source();
    state_ = state::FAULT;
    pid_.reset();
    return;
  }
  if (effort_cut_) {
    state_ = state::FAULT;
    return;
  }
  if (state_ == state::IDLE) {
    state_ = state::FAULT;  // already at rest
    return;
  }
  begin_rest_blend(state::FAULT);
}

void Controller::note_loop_overrun() {
  ++counters_.loop_overruns;
  overrun_pending_ = true;
}

bool Controller::telemetry_pop(TelemetrySample* out) {
  if (tel_head_ == tel_tail_) return false;
  *out = tel_[tel_tail_ % kTelemetryRing];
  ++tel_tail_;
  return true;
}

// One tick, in the order the steps run (each step is a private member below):
//   read q1; calibration ticks do nothing else; faults; reference; q2 limiter; PIDF on q1;
//   integrals and telemetry (RECORD only); limits (latched next tick); outputs; timeline.
void Controller::tick() {
  ++tick_count_;
  int32_t y = 0;
  const bool enc_ok = board_->read_q1(&y);
  snap_.q1_q16 = y;
  if (state_ >= state::CALIBRATING) {  // the rare states, one compare on the hot path
    if (state_ == state::CALIBRATING) {
      calibration_step();
    } else {
      step_tick(enc_ok, y);
    }
    return;
  }
  latch_tick_faults(enc_ok, y);
  int32_t r1 = 0, r2 = 0;
  reference(&r1, &r2);
  snap_.q1_ref_q16 = r1;
  snap_.q2_ref_q16 = r2;
  limit_q2(r2);
  // A bad encoder frame holds the effort at zero this tick (issue 11 §3: the coils carry no
  // current within one tick); ENCODER latches after kEncoderFaultTicks of them in a row.
  const PidfOut o = effort_cut_ || !enc_ok ? PidfOut{0, 0, false} : pid_.step(fx_, r1, y);
  snap_.u_q8 = o.u_q8;
  snap_.error_q16 = o.error_q16;
  snap_.saturated = o.saturated;
  if (!effort_cut_) {
    if (state_ == state::RECORD) {
      accumulate_integrals(o);
      sample_telemetry(y, r1, o.u_q8);
    }
    check_limits(y, o.error_q16);
    check_runaway(y, o);
  }
  board_->write_q1_effort(o.u_q8);
  board_->write_q2_angle(q2_cmd_q16_);
  advance_timeline();
}

// A calibration run owns the motor: the board steps it until it reports the outcome.
void Controller::calibration_step() {
  CalibOutcome o;
  Calibrator* cal = board_->calibrator();  // CALIBRATING only with one (calib_run)
  if (cal && !cal->calib_tick(&o)) return;
  if (!cal) o = CalibOutcome{calib_result::ABORTED, 0, 0.0f};
  calib_outcome_ = o;
  calib_done_pending_ = true;
  velocity_ticks_ = 0;  // the board re-zeroes q1 after a run: no travel across it
  // A valid new table clears NO_CALIBRATION (Core, when it sends CALIB_DONE); any other
  // latched fault keeps the device in FAULT.
  const uint32_t cleared_by_run = o.result == calib_result::OK ? fault::NO_CALIBRATION : 0u;
  state_ = (faults_ & ~cleared_by_run) ? state::FAULT : state::IDLE;
  pid_.reset();
}

// STEPPING: the faults as in any tick, then the step's constant effort (none on a bad frame),
// the position and velocity checks of rest, and the end of the step after its ticks.
void Controller::step_tick(bool enc_ok, int32_t y) {
  latch_tick_faults(enc_ok, y);
  snap_.q1_ref_q16 = 0;
  snap_.q2_ref_q16 = 0;
  snap_.q2_cmd_q16 = q2_cmd_q16_;
  snap_.saturated = false;
  snap_.error_q16 = -y;
  if (state_ != state::STEPPING) {  // a fault cut the step (latch(): FAULT, effort cut)
    snap_.u_q8 = 0;
    board_->write_q1_effort(0);
    board_->write_q2_angle(q2_cmd_q16_);
    return;
  }
  const int32_t u = enc_ok ? step_u_q8_ : 0;
  snap_.u_q8 = u;
  check_limits(y, 0);
  if (abs_i32(y) > q1_hard_limit_q16_) {
    limit_pending_ |= fault::RUNAWAY;
    limit_detail_q16_ = y;
  }
  check_velocity(y);
  board_->write_q1_effort(u);
  board_->write_q2_angle(q2_cmd_q16_);
  if (step_.ticks == 0) step_.q1_start_q16 = y;
  step_.q1_end_q16 = y;
  if (++step_.ticks >= step_ticks_total_) {
    step_.status = result_status::COMPLETE;
    state_ = state::IDLE;
    velocity_ticks_ = 0;
    pid_.reset();
  }
}

// RUNAWAY's velocity criterion, once per window: |q1 travel| over fx_.velocity_window_ticks
// beyond fx_.runaway_travel_q16 (latched next tick, like the limits).
void Controller::check_velocity(int32_t y) {
  if (velocity_ticks_ != 0 && velocity_ticks_ >= fx_.velocity_window_ticks) {
    if (abs_i32(y - velocity_start_q16_) > fx_.runaway_travel_q16) {
      limit_pending_ |= fault::RUNAWAY;
      limit_detail_q16_ = y;
    }
    velocity_ticks_ = 0;
  }
  if (velocity_ticks_++ == 0) velocity_start_q16_ = y;
}

// Faults found before the reference is computed: encoder, overrun, the previous tick's limits,
// the watchdog.
void Controller::latch_tick_faults(bool enc_ok, int32_t y) {
  if (enc_ok) {
    enc_bad_run_ = 0;
  } else {
    ++counters_.encoder_errors;
    if (++enc_bad_run_ >= kEncoderFaultTicks) latch(fault::ENCODER, y);
  }
  if (overrun_pending_) {
    overrun_pending_ = false;
    latch(fault::LOOP_OVERRUN, 0);
  }
  if (limit_pending_) {  // found by the previous tick's checks
    latch(limit_pending_, limit_detail_q16_);
    limit_pending_ = 0;
  }
  if (moving() && tick_count_ - last_rx_tick_ > fx_.watchdog_ticks) latch(fault::WATCHDOG, y);
}

// The reference of both axes for this tick (q16 rad); advances the phases of the slots used.
void Controller::reference(int32_t* r1, int32_t* r2) {
  switch (state_) {
    case state::BLEND: {
      int32_t f1, f2, t1, t2;
      eval_source(from_, &f1, &f2);
      eval_slot(cur_, &t1, &t2);
      const int32_t w = blend_weight_q16(phase_k_);
      *r1 = lerp_q16(f1, t1, w);
      *r2 = lerp_q16(f2, t2, w);
      return;
    }
    case state::SETTLE:
    case state::RECORD:
    case state::HOLD:
      eval_slot(cur_, r1, r2);
      return;
    default:
      if (rest_blend_) {
        int32_t f1, f2;
        eval_source(from_, &f1, &f2);
        const int32_t w = blend_weight_q16(rest_k_);
        *r1 = lerp_q16(f1, 0, w);
        *r2 = lerp_q16(f2, 0, w);
      }
      return;
  }
}

// q2: the command follows the reference at most q2_step per tick, inside +-q2_limit; frozen
// while the effort is cut.
void Controller::limit_q2(int32_t r2) {
  if (!effort_cut_) {
    const int32_t step = fx_.q2_step_q16;
    const int32_t d = clamp_i32(r2 - q2_cmd_q16_, -step, step);
    q2_cmd_q16_ = clamp_i32(q2_cmd_q16_ + d, -fx_.q2_limit_q16, fx_.q2_limit_q16);
  }
  snap_.q2_cmd_q16 = q2_cmd_q16_;
}

// RECORD: the effort sums, the worst tracking error and the saturated ticks of the episode.
void Controller::accumulate_integrals(const PidfOut& o) {
  const int32_t u = o.u_q8;
  const int32_t au = abs_i32(u);
  acc_.sum_abs_u_q8 += au;
  acc_.sum_u_q8 += u;
  acc_.sum_u2_q16 += static_cast<int64_t>(static_cast<uint32_t>(au) * static_cast<uint32_t>(au));
  ++acc_.sample_count;
  const int32_t abs_e = abs_i32(o.error_q16);
  if (abs_e > acc_.max_tracking_error_q16) acc_.max_tracking_error_q16 = abs_e;
  if (o.saturated) ++acc_.saturated_ticks;
}

// RECORD: every telemetry_decimation-th tick a sample into the ring (dropped, and counted, when
// the loop has not emptied it).
void Controller::sample_telemetry(int32_t y, int32_t r1, int32_t u) {
  if (!fx_.telemetry_decimation) return;
  if (tel_countdown_ != 0) {
    --tel_countdown_;
    return;
  }
  tel_countdown_ = fx_.telemetry_decimation - 1u;
  if (tel_head_ - tel_tail_ >= static_cast<uint32_t>(kTelemetryRing)) {
    ++acc_.telemetry_dropped;
    ++counters_.telemetry_dropped;
    return;
  }
  TelemetrySample& t = tel_[tel_head_ % kTelemetryRing];
  t.episode_id = acc_.episode_id;
  t.sample_index = phase_k_;
  t.q1_q16 = y;
  t.q1_ref_q16 = r1;
  t.q2_cmd_q16 = q2_cmd_q16_;
  t.u_q8 = u;
  ++tel_head_;
  ++acc_.telemetry_sent;
  ++counters_.telemetry_sent;
}

// Limits: latched at the start of the next tick, so every state change happens before a
// reference is computed or in the timeline step.
void Controller::check_limits(int32_t y, int32_t error_q16) {
  if (abs_i32(y) > fx_.q1_limit_q16) {
    limit_pending_ = fault::POSITION_LIMIT;
    limit_detail_q16_ = y;
  } else if (abs_i32(error_q16) > fx_.tracking_limit_q16 &&
             (moving() || state_ == state::STOPPING)) {
    limit_pending_ = fault::TRACKING_LIMIT;
    limit_detail_q16_ = error_q16;
  }
}

// Level 2 (controller.h): q1 beyond the hard limit; or, with the reference at or blending to
// rest, the effort saturated at one sign for a whole window while |e| grew by the growth limit
// and q1 did not speed up the way the loop pushes by kRunawayAccelRadS2 (a motor pushing the
// wrong way speeds it up the other way, one without a hold on q1 -- swapped coils, another
// motor's table -- leaves it to gravity; a loop braking a swing speeds it up its way, however
// the moving reference of a blend to rest makes |e| grow); or saturated for kStallS without a
// break. Latched (cutting the effort) next tick.
void Controller::check_runaway(int32_t y, const PidfOut& o) {
  // Without a calibration table the board drives nothing (and q1 is the raw encoder angle): a
  // shaft turned by hand while calibrating the bare motor is no runaway.
  if (faults_ & fault::NO_CALIBRATION) {  // (a table's arrival restarts the velocity window)
    saturated_run_ticks_ = 0;
    stall_ticks_ = 0;
    return;
  }
  if (abs_i32(y) > q1_hard_limit_q16_) {
    limit_pending_ |= fault::RUNAWAY;  // with POSITION_LIMIT (q1_limit <= the hard limit)
    limit_detail_q16_ = y;
    return;
  }
  if (moving()) {
    saturated_run_ticks_ = 0;
    stall_ticks_ = 0;
    velocity_ticks_ = 0;
    return;
  }
  if (rest_blend_) {
    velocity_ticks_ = 0;  // the blend's source may be a running trajectory
  } else {
    check_velocity(y);
  }
  if (!o.saturated) {
    saturated_run_ticks_ = 0;
    stall_ticks_ = 0;
    return;
  }
  if (++stall_ticks_ >= stall_window_ticks_) {
    limit_pending_ |= fault::RUNAWAY;
    limit_detail_q16_ = o.error_q16;
    stall_ticks_ = 0;
  }
  const bool push_up = o.u_q8 > 0;
  const int32_t abs_e = abs_i32(o.error_q16);
  if (saturated_run_ticks_ == 0 || push_up != saturated_push_up_) {  // a window begins
    saturated_push_up_ = push_up;
    saturated_start_q16_ = y;
    saturated_start_error_q16_ = abs_e;
    saturated_run_ticks_ = 0;
  }
  // q1's travel the way the loop pushes since the window began (q16 rad)
  const int32_t along = push_up ? y - saturated_start_q16_ : saturated_start_q16_ - y;
  const uint32_t half = runaway_window_ticks_ / 2u;
  if (++saturated_run_ticks_ == half + 1u) saturated_mid_along_q16_ = along;
  if (saturated_run_ticks_ <= 2u * half) return;
  // 2 * half ticks since the window's first: two equally long halves, so the second's travel
  // less the first's is q1's acceleration along the push times (half ticks)^2
  saturated_run_ticks_ = 0;  // the next window starts on the next saturated tick
  const int32_t speed_up = along - 2 * saturated_mid_along_q16_;  // second - first
  if (abs_e - saturated_start_error_q16_ >= runaway_growth_q16_ &&
      speed_up < runaway_speed_up_q16_) {
    limit_pending_ |= fault::RUNAWAY;
    limit_detail_q16_ = o.error_q16;
  }
}

// The episode timeline: BLEND -> SETTLE -> RECORD -> result -> next or HOLD; rest blends end.
void Controller::advance_timeline() {
  if (episode_running_) ++acc_.episode_ticks;
  switch (state_) {
    case state::BLEND:
      if (++phase_k_ >= fx_.blend_ticks) {
        from_ = Source();
        phase_k_ = 0;
        state_ = slots_[cur_].traj.settle_ticks ? state::SETTLE : state::RECORD;
        tel_countdown_ = 0;
      }
      return;
    case state::SETTLE:
      if (++phase_k_ >= slots_[cur_].traj.settle_ticks) {
        phase_k_ = 0;
        state_ = state::RECORD;
        tel_countdown_ = 0;
      }
      return;
    case state::RECORD:
      if (++phase_k_ >= slots_[cur_].traj.record_ticks) {
        finish_episode(result_status::COMPLETE);
        phase_k_ = 0;
        if (loaded_ != started_) {
          start_next(true);
        } else {
          state_ = state::HOLD;
        }
      }
      return;
    case state::HOLD:
      if (loaded_ != started_) start_next(true);
      return;
    default:
      if (rest_blend_ && ++rest_k_ >= fx_.blend_ticks) {
        rest_blend_ = false;
        from_ = Source();
        cur_ = -1;
        if (state_ == state::STOPPING) state_ = state::IDLE;
      }
      return;
  }
}

// ---------------------------------------------------------------------------------------------
// Commands (loop context, lock held)

CommandReply Controller::load(const CompiledTrajectory& traj) {
  LoadTicket ticket;
  const CommandReply r = load_check(traj.episode_id, &ticket);
  if (r.nack || r.duplicate) return r;
  load_fill(ticket, traj);
  return load_publish(ticket, traj);
}

void Controller::load_fill(const LoadTicket& ticket, const CompiledTrajectory& traj) {
  Slot& s = slots_[ticket.slot];
  s.traj = traj;
  s.phase_bam = 0;
}

CommandReply Controller::load_publish(const LoadTicket& ticket, const CompiledTrajectory& traj) {
  // Between load_check and here only ticks ran (the loop is this command): they can start a
  // queued trajectory (the slot at loaded_ stays free), post results of episodes that were
  // running or queued then (load_check answered those), or clear the queue (loaded_ moves). So
  // an unchanged loaded_ means load_check's answer and slot still hold: no second check, which
  // would keep interrupts off as long again (issue 11 §3: ~250 cycles on the image).
  CommandReply r;
  if (loaded_ != ticket.loaded) {
    LoadTicket now;
    r = load_check(traj.episode_id, &now);
    if (r.nack || r.duplicate) return r;
    load_fill(now, traj);
  }
  ++loaded_;  // published: the tick sees the slot only now
  any_accepted_ = true;
  highest_accepted_ = traj.episode_id;
  return r;
}

CommandReply Controller::load_check(uint32_t id, LoadTicket* ticket) const {
  CommandReply r;
  for (uint32_t n = started_; n != loaded_; ++n) {
    if (slots_[slot_of(n)].traj.episode_id == id) {
      r.duplicate = true;
      return r;
    }
  }
  if (episode_running_ && acc_.episode_id == id) {
    r.duplicate = true;
    return r;
  }
  if (kept_result(id)) {
    r.duplicate = true;
    return r;
  }
  if (any_accepted_ && id < highest_accepted_) {
    r.nack = nack::EPISODE_STALE;
    r.detail_value = static_cast<float>(highest_accepted_);
    return r;
  }
  if (loaded_ - started_ >= static_cast<uint32_t>(kQueueCapacity)) {
    r.nack = nack::QUEUE_FULL;
    return r;
  }
  ticket->loaded = loaded_;
  ticket->slot = slot_of(loaded_);
  return r;
}

CommandReply Controller::start() {
  CommandReply r;
  if (faults_) {
    r.nack = nack::FAULT_ACTIVE;
  } else if (state_ != state::IDLE && state_ != state::STOPPING) {
    r.nack = nack::BUSY;
  } else if (loaded_ == started_) {
    r.nack = nack::NOTHING_LOADED;
  } else if (state_ == state::STOPPING) {
    // A start from the soft stop: the stop blend ends where its reference is now (the last
    // tick's), and the episode's BLEND goes from that point to the new trajectory. The loop
    // keeps running (no PIDF restart: its reference goes on without a step).
    point_q1_q16_ = snap_.q1_ref_q16;
    point_q2_q16_ = snap_.q2_ref_q16;
    start_next(false);
  } else {
    pid_.reset();
    point_q1_q16_ = 0;  // rest
    point_q2_q16_ = 0;
    start_next(false);
  }
  return r;
}

CommandReply Controller::stop() {
  CommandReply r;
  loaded_ = started_;
  if (state_ == state::STEPPING) {
    step_.status = result_status::ABORTED;
    state_ = state::IDLE;
    velocity_ticks_ = 0;
    pid_.reset();
  } else if (state_ == state::CALIBRATING) {
    abort_calibration();
  } else if (moving()) {
    defer_result_ = true;
    finish_episode(result_status::ABORTED);
    defer_result_ = false;
    begin_rest_blend(state::STOPPING);
  }
  return r;
}

CommandReply Controller::estop() {
  CommandReply r;  // (not CommandReply(): its value-initialisation is a memset, ~60 cycles)
  defer_result_ = true;
  latch(fault::ESTOP, snap_.q1_q16);
  defer_result_ = false;
  return r;
}

CommandReply Controller::clear_faults(uint32_t mask) {
  faults_ &= ~mask;
  if (effort_cut_ && !(faults_ & fault::kCutEffort)) {
    effort_cut_ = false;
    pid_.reset();
    q2_cmd_q16_ = snap_.q2_cmd_q16;
  }
  if (faults_ == 0 && state_ == state::FAULT) state_ = rest_blend_ ? state::STOPPING : state::IDLE;
  return CommandReply();
}

CommandReply Controller::apply_config(const Config& cfg, const ControlFx& fx) {
  CommandReply r;
  if (state_ != state::IDLE && state_ != state::FAULT) {
    r.nack = nack::BUSY;
    return r;
  }
  if (rest_blend_) {  // a soft stop in FAULT still blending: its length must not change
    r.nack = nack::BUSY;
    return r;
  }
  cfg_ = cfg;
  fx_ = fx;
  // New gains restart the PIDF: an integral wound up under the old gains would otherwise stay
  // (frozen for ever when the new ki is 0). Configs change only at rest, so the bump is small.
  pid_.reset();
  return r;
}

CommandReply Controller::calib_run() {
  CommandReply r;
  Calibrator* cal = board_->calibrator();
  if (cal == nullptr || !cal->calib_run_supported()) {
    r.nack = nack::UNSUPPORTED;
  } else if (faults_ & ~fault::NO_CALIBRATION) {
    r.nack = nack::FAULT_ACTIVE;
  } else if (state_ != state::IDLE && state_ != state::FAULT) {
    r.nack = nack::BUSY;
  } else if (!cal->calib_begin()) {
    r.nack = nack::BUSY;
  } else {
    state_ = state::CALIBRATING;
    pid_.reset();
  }
  return r;
}

void Controller::q1_restarted() {
  velocity_ticks_ = 0;
  saturated_run_ticks_ = 0;
  stall_ticks_ = 0;
}

CommandReply Controller::open_loop_step(int32_t u_q8, uint32_t ticks) {
  CommandReply r;
  if (faults_) {
    r.nack = nack::FAULT_ACTIVE;
  } else if (state_ != state::IDLE) {
    r.nack = nack::BUSY;
  } else {
    step_.status = result_status::COMPLETE;  // (field by field: StepOutcome() is a memset)
    step_.ticks = 0;
    step_.q1_start_q16 = 0;
    step_.q1_end_q16 = 0;
    step_u_q8_ = u_q8;
    step_ticks_total_ = ticks < 1u ? 1u : ticks;
    velocity_ticks_ = 0;
    state_ = state::STEPPING;
  }
  return r;
}

bool Controller::result_number(uint32_t episode_id, uint32_t* n) const {
  const uint32_t kept = results_posted_ < kKeptResults ? results_posted_ : kKeptResults;
  for (uint32_t i = 0; i < kept; ++i) {
    const uint32_t k = results_posted_ - 1 - i;
    if (kept_[k % kKeptResults].episode_id == episode_id) {
      *n = k;
      return true;
    }
  }
  return false;
}

}  // namespace flaplab
