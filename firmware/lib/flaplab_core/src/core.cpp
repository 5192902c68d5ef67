#include "core.h"

#include <math.h>
#include <string.h>

namespace flaplab {

namespace pr = protocol;

namespace {
constexpr float kQ16ToUnit = 1.0f / 65536.0f;
constexpr float kQ8ToUnit = 1.0f / config_scale::effort_limit_counts;  // effort u_q8 -> counts
constexpr uint8_t kAckDuplicate = 0x01;
constexpr uint8_t kHelloCalibrationValid = 0x01;
// The duplicate marker of a re-sent cached reply: bit0 of its flags (HELLO: bit1, bit0 being
// "calibration valid").
constexpr uint8_t kReplyDuplicate = 0x01;
constexpr uint8_t kHelloDuplicate = 0x02;
constexpr uint8_t kDiagDuplicate = 0x04;  // DIAG's bit0 and bit1 say what its values are

float q16(int32_t v) {
  return static_cast<float>(v) * kQ16ToUnit;
}
}  // namespace

Core::Core(Board& board, const DeviceInfo& info)
    : board_(board),
      info_(info),
      ctl_(board, info.limits.loop_rate_hz, info.limits.q1_hard_limit_rad),
      rate_mhz_(static_cast<uint64_t>(lroundf(info.limits.loop_rate_hz * 1000.0f))) {}

Config Core::default_config() const {
  Config c;
  c.gravity_gain_counts = info_.gravity_gain_counts;
  if (c.effort_limit_counts > info_.limits.effort_max_counts)
    c.effort_limit_counts = info_.limits.effort_max_counts;
  if (c.q1_limit_rad > info_.limits.q1_hard_limit_rad)
    c.q1_limit_rad = info_.limits.q1_hard_limit_rad;
  if (c.q2_limit_rad > info_.limits.q2_hard_limit_rad)
    c.q2_limit_rad = info_.limits.q2_hard_limit_rad;
  return c;
}

TrajectoryLimits Core::trajectory_limits() const {
  const Config& c = ctl_.config();
  return TrajectoryLimits{c.q1_limit_rad, c.q2_limit_rad, kFreqMinHz, kFreqMaxHz,
                          kHarmonicsPerAxis};
}

void Core::boot() {
  {
    Lock lock(board_);
    ctl_.reset(default_config());
    latch_missing_calibration();
  }
  dec_ = pr::FrameDecoder();
  tx_len_ = 0;
  tx_seq_ = 0;
  tx_frames_ = 0;
  hello_pending_ = true;
  results_sent_ = 0;
  faults_to_send_ = 0;
  calib_done_to_send_ = false;
  have_last_ = false;
  calib_next_chunk_ = 0;
  calib_chunks_ = 0;
}

uint32_t Core::uptime_ms() const {
  // Loop context: ticks * 1000 / rate in integers (rate in mHz), exact to the millisecond.
  const uint64_t t = ctl_.tick_count();
  return static_cast<uint32_t>(t * 1000000u / rate_mhz_);
}

bool Core::queue_payload(pr::MsgType type, const uint8_t* payload, size_t len) {
  pr::Header h;
  h.type = static_cast<uint8_t>(type);
  h.seq = tx_seq_;
  const size_t n = pr::encode_frame(h, payload, len, tx_ + tx_len_, tx_free());
  if (n == 0) return false;
  tx_len_ += n;
  ++tx_seq_;
  ++tx_frames_;
  return true;
}

void Core::flush() {
  while (tx_len_ > 0) {
    const size_t n = board_.serial_write(tx_, tx_len_);
    // A board answering more than it was given (e.g. a USB stack's (size_t)-1 passed through)
    // took nothing we can account for: keep the bytes, try again next poll.
    if (n == 0 || n > tx_len_) return;
    memmove(tx_, tx_ + n, tx_len_ - n);
    tx_len_ -= n;
  }
}

pr::Hello Core::make_hello(uint16_t re_seq) const {
  pr::Hello h;
  h.protocol_version = pr::PROTOCOL_VERSION;
  h.device_kind = static_cast<pr::DeviceKind>(info_.device_kind);
  h.re_seq = re_seq;
  h.fw_major = kFwMajor;
  h.fw_minor = kFwMinor;
  h.fw_patch = kFwPatch;
  h.harmonics_per_axis = static_cast<uint8_t>(kHarmonicsPerAxis);
  h.schema_hash = pr::SCHEMA_HASH;
  h.loop_rate_hz = info_.limits.loop_rate_hz;
  h.freq_min_hz = kFreqMinHz;
  h.freq_max_hz = kFreqMaxHz;
  h.q1_hard_limit_rad = info_.limits.q1_hard_limit_rad;
  h.q2_hard_limit_rad = info_.limits.q2_hard_limit_rad;
  h.effort_max_counts = info_.limits.effort_max_counts;
  h.max_payload = static_cast<uint16_t>(pr::MAX_PAYLOAD);
  h.queue_capacity = static_cast<uint8_t>(kQueueCapacity);
  const Calibrator* cal = board_.calibrator();
  h.flags = (cal == nullptr || cal->calibration_valid()) ? kHelloCalibrationValid : 0;
  return h;
}

pr::EpisodeResult Core::to_wire(const EpisodeResult& r, uint16_t re_seq) const {
  pr::EpisodeResult m;
  m.re_seq = re_seq;
  m.status = static_cast<pr::ResultStatus>(r.status);
  m.episode_id = r.episode_id;
  m.sample_count = r.sample_count;
  m.sum_abs_u_q8 = r.sum_abs_u_q8;
  m.sum_u_q8 = r.sum_u_q8;
  m.sum_u2_q16 = r.sum_u2_q16;
  m.max_tracking_error_rad = q16(r.max_tracking_error_q16);
  m.saturated_ticks = r.saturated_ticks;
  m.fault_bits = r.fault_bits;
  m.episode_ticks = r.episode_ticks;
  m.telemetry_sent = r.telemetry_sent;
  m.telemetry_dropped = r.telemetry_dropped;
  return m;
}

namespace {
// The cached reply payload p (len bytes) of message M, with bit `bit` set in its flags.
template <class M>
bool with_flag(uint8_t* p, size_t len, uint8_t bit) {
  M m;
  if (!pr::unpack(p, len, m)) return false;
  m.flags = static_cast<uint8_t>(m.flags | bit);
  size_t out = 0;
  return pr::pack(m, p, len, out) && out == len;
}
}  // namespace

void Core::resend_duplicate() {
  uint8_t p[pr::MAX_PAYLOAD];
  memcpy(p, reply_payload_, reply_len_);
  switch (reply_type_) {
    case pr::MsgType::ACK:
      with_flag<pr::Ack>(p, reply_len_, kAckDuplicate);
      break;
    case pr::MsgType::HELLO:
      with_flag<pr::Hello>(p, reply_len_, kHelloDuplicate);
      break;
    case pr::MsgType::PONG:
      with_flag<pr::Pong>(p, reply_len_, kReplyDuplicate);
      break;
    case pr::MsgType::CONFIG:
      with_flag<pr::Config>(p, reply_len_, kReplyDuplicate);
      break;
    case pr::MsgType::STATUS:
      with_flag<pr::Status>(p, reply_len_, kReplyDuplicate);
      break;
    case pr::MsgType::EPISODE_RESULT:
      with_flag<pr::EpisodeResult>(p, reply_len_, kReplyDuplicate);
      break;
    case pr::MsgType::CALIB_DATA:
      with_flag<pr::CalibData>(p, reply_len_, kReplyDuplicate);
      break;
    case pr::MsgType::DIAG:
      with_flag<pr::Diag>(p, reply_len_, kDiagDuplicate);
      break;
    default:
      break;  // NACK: the same refusal again (nothing was executed either time)
  }
  if (!queue_payload(reply_type_, p, reply_len_)) ++replies_dropped_;
}

void Core::reply_ack(bool duplicate) {
  pr::Ack a;
  a.re_seq = cmd_seq_;
  a.re_type = cmd_type_;
  a.flags = duplicate ? kAckDuplicate : 0;
  reply(a);
}

void Core::reply_nack(uint8_t code, int16_t index, float value) {
  pr::Nack n;
  n.re_seq = cmd_seq_;
  n.re_type = cmd_type_;
  n.code = static_cast<pr::NackCode>(code);
  n.detail_index = index;
  n.detail_value = value;
  reply(n);
}

void Core::reply_command(const CommandReply& r) {
  if (r.nack) {
    reply_nack(r.nack, r.detail_index, r.detail_value);
  } else {
    reply_ack(r.duplicate);
  }
}

void Core::handle_frame(const pr::FrameView& f) {
  const uint16_t seq = f.header.seq;
  const uint8_t type = f.header.type;
  const pr::MessageCheck c = pr::check_message(f, pr::Sender::HOST);
  {
    Lock lock(board_);
    ctl_.host_frame_received();  // any frame that passed the framing checks keeps the watchdog
                                 // quiet
  }
  if (f.header.version != pr::PROTOCOL_VERSION) {
    // Not one of our frames: answered in our version, not executed.
    pr::Nack n;
    n.re_seq = seq;
    n.re_type = type;
    n.code = pr::NackCode::BAD_VERSION;
    n.detail_index = -1;
    n.detail_value = static_cast<float>(f.header.version);
    queue(n);
    return;
  }
  if (!c.ok) {
    pr::Nack n;
    n.re_seq = seq;
    n.re_type = type;
    n.code = c.code;
    n.detail_index = -1;
    n.detail_value = static_cast<float>(f.payload_len);
    queue(n);
    return;
  }
  uint8_t hdr[pr::HEADER_BYTES] = {f.header.version, type, static_cast<uint8_t>(seq),
                                   static_cast<uint8_t>(seq >> 8)};
  const uint32_t crc = pr::crc32(f.payload, f.payload_len, pr::crc32(hdr, sizeof hdr));
  if (have_last_ && seq == last_seq_ && crc == last_crc_) {
    resend_duplicate();
    return;
  }
  execute(f);
  have_last_ = true;
  last_seq_ = seq;
  last_crc_ = crc;
}

// Decode the command's payload (already checked by check_message: length and type).
template <class M>
M decoded(const pr::FrameView& f) {
  M m;
  pr::decode_message(f, m);
  return m;
}

void Core::execute(const pr::FrameView& f) {
  cmd_seq_ = f.header.seq;
  cmd_type_ = f.header.type;
  switch (static_cast<pr::MsgType>(cmd_type_)) {
    case pr::MsgType::GET_INFO:
      return reply(make_hello(cmd_seq_));
    case pr::MsgType::PING:
      return on_ping(decoded<pr::Ping>(f));
    case pr::MsgType::GET_CONFIG:
      return reply(config_to_wire(ctl_.config(), cmd_seq_));
    case pr::MsgType::SET_CONFIG:
      return on_set_config(decoded<pr::SetConfig>(f));
    case pr::MsgType::LOAD_TRAJECTORY:
      return on_load_trajectory(decoded<pr::LoadTrajectory>(f));
    case pr::MsgType::START:
      ctl_.prepare_start();  // zeroes the accumulator outside the lock when it safely can
      return reply_command(locked(&Controller::start));
    case pr::MsgType::STOP:
      return reply_command(locked(&Controller::stop));
    case pr::MsgType::ESTOP:
      return reply_command(locked(&Controller::estop));
    case pr::MsgType::CLEAR_FAULTS:
      return on_clear_faults(decoded<pr::ClearFaults>(f));
    case pr::MsgType::CALIB_RUN:
      return reply_command(locked(&Controller::calib_run));
    case pr::MsgType::GET_STATUS:
      return on_get_status();
    case pr::MsgType::GET_DIAG:
      return on_get_diag();
    case pr::MsgType::OPEN_LOOP_STEP:
      return on_open_loop_step(decoded<pr::OpenLoopStep>(f));
    case pr::MsgType::GET_RESULT:
      return on_get_result(decoded<pr::GetResult>(f));
    case pr::MsgType::CALIB_READ:
      return on_calib_read(decoded<pr::CalibRead>(f));
    case pr::MsgType::CALIB_WRITE:
      return on_calib_write(decoded<pr::CalibWrite>(f));
    case pr::MsgType::SIL_RESTART:
      return on_sil_restart(decoded<pr::SilRestart>(f));
    default:
      return reply_nack(nack::UNKNOWN_TYPE);
  }
}

CommandReply Core::locked(CommandReply (Controller::*command)()) {
  CommandReply r;
  bool deferred;
  {
    Lock lock(board_);
    r = (ctl_.*command)();
    deferred = ctl_.result_deferred();
  }
  if (deferred) {
    ctl_.copy_deferred_result();
    Lock lock(board_);
    ctl_.post_deferred_result();
  }
  return r;
}

DeviceStatus Core::status() const {
  Lock lock(board_);
  return DeviceStatus{ctl_.state(), ctl_.faults()};
}

bool Core::copy_posted_result(uint32_t n, EpisodeResult* out) const {
  *out = ctl_.posted_result(n);  // outside the lock (a 64-byte copy), then checked whole
  Lock lock(board_);
  return ctl_.result_kept(n);
}

uint8_t Core::locked_state() const {
  Lock lock(board_);
  return ctl_.state();
}

void Core::latch_missing_calibration() {
  const Calibrator* cal = board_.calibrator();
  if (cal && !cal->calibration_valid()) ctl_.latch_from_loop(fault::NO_CALIBRATION);
}

void Core::clear_no_calibration() {
  if (ctl_.faults() & fault::NO_CALIBRATION) ctl_.clear_faults(fault::NO_CALIBRATION);
}

void Core::on_ping(const pr::Ping& m) {
  pr::Pong p;
  p.re_seq = cmd_seq_;
  p.token = m.token;
  p.uptime_ms = uptime_ms();
  reply(p);
}

void Core::on_set_config(const pr::SetConfig& m) {
  const Config cfg = config_from_wire(m);
  const int bad = config_invalid_field(cfg, info_.limits);
  if (bad >= 0) {
    reply_nack(nack::BAD_VALUE, static_cast<int16_t>(bad), config_field_value(cfg, bad));
    return;
  }
  const ControlFx fx = make_control_fx(cfg, info_.limits.loop_rate_hz);
  CommandReply r;
  {
    Lock lock(board_);
    r = ctl_.apply_config(cfg, fx);
  }
  reply_command(r);
}

void Core::on_load_trajectory(const pr::LoadTrajectory& m) {
  const uint8_t st = locked_state();
  if (st == state::FAULT) {
    reply_nack(nack::FAULT_ACTIVE);
    return;
  }
  if (st == state::CALIBRATING) {
    reply_nack(nack::BUSY);
    return;
  }
  TrajectorySpec spec;
  spec.episode_id = m.episode_id;
  spec.frequency_hz = m.frequency_hz;
  spec.unrecorded_half_periods = m.unrecorded_half_periods;
  spec.recorded_periods = m.recorded_periods;
  static_assert(sizeof m.q1_coeffs_rad == sizeof spec.coeffs_rad[0] &&
                    sizeof m.q2_coeffs_rad == sizeof spec.coeffs_rad[1],
                "the wire's coefficients are the spec's, axis by axis");
  memcpy(spec.coeffs_rad[0], m.q1_coeffs_rad, sizeof m.q1_coeffs_rad);
  memcpy(spec.coeffs_rad[1], m.q2_coeffs_rad, sizeof m.q2_coeffs_rad);
  const ValidationResult v = validate_trajectory(spec, trajectory_limits());
  if (v.code) {
    reply_nack(v.code, v.detail_index, v.detail_value);
    return;
  }
  CompiledTrajectory t;
  compile_trajectory(spec, info_.limits.loop_rate_hz, &t);
  // Checked and published with the tick held; the copy into the free slot in between is not.
  Controller::LoadTicket ticket;
  CommandReply r;
  {
    Lock lock(board_);
    r = ctl_.load_check(t.episode_id, &ticket);
  }
  if (!r.nack && !r.duplicate) {
    ctl_.load_fill(ticket, t);
    Lock lock(board_);
    r = ctl_.load_publish(ticket, t);
  }
  reply_command(r);
}

void Core::on_sil_restart(const pr::SilRestart& m) {
  if (!board_.restart_supported()) {
    reply_nack(nack::UNSUPPORTED);
    return;
  }
  {
    Lock lock(board_);
    const uint8_t st = ctl_.state();
    const bool rests =
        st == state::IDLE || st == state::FAULT || (st == state::HOLD && ctl_.queued() == 0);
    if (!rests) {
      reply_nack(nack::BUSY);
      return;
    }
    ctl_.restart();
  }
  faults_to_send_ = 0;  // reports of what the restart cleared
  board_.restart(m.episode, m.attempt);
  reply_ack(false);
}

void Core::on_clear_faults(const pr::ClearFaults& m) {
  CommandReply r;
  {
    Lock lock(board_);
    r = ctl_.clear_faults(m.mask);
    latch_missing_calibration();  // its cause persists
  }
  reply_command(r);
}

void Core::on_get_status() {
  pr::Status s;
  s.re_seq = cmd_seq_;
  {
    Lock lock(board_);
    s.state = static_cast<pr::State>(ctl_.state());
    s.queued = static_cast<uint8_t>(ctl_.queued());
    s.faults = ctl_.faults();
    s.active_episode_id = ctl_.active_episode_id();
    s.last_result_episode_id = ctl_.last_result_episode_id();
    s.telemetry_dropped = ctl_.counters().telemetry_dropped;
    s.loop_overruns = ctl_.counters().loop_overruns;
    s.encoder_errors = ctl_.counters().encoder_errors;
  }
  s.uptime_ms = uptime_ms();
  s.rx_frames = dec_.counters().frames;
  s.rx_crc_errors = dec_.counters().crc_errors;
  s.rx_framing_errors = dec_.counters().framing_errors();
  s.tx_frames = tx_frames_;
  s.rx_bytes_dropped = board_.serial_rx_dropped();
  s.replies_dropped = replies_dropped_;
  s.rx_held_polls = rx_held_polls_;
  reply(s);
}

void Core::on_get_diag() {
  constexpr uint8_t kDiagHasClock = 0x01, kDiagHasEncoder = 0x02;
  pr::Diag d;
  d.re_seq = cmd_seq_;
  d.flags = 0;
  uint32_t us = 0;
  int32_t q1 = 0;
  StepOutcome step;
  bool have_clock;
  {
    Lock lock(board_);  // the tick count and the clock at one moment
    d.tick_count = ctl_.tick_count();
    have_clock = board_.clock_us(&us);
    q1 = ctl_.last().q1_q16;
    step = ctl_.step_outcome();
  }
  if (have_clock) d.flags |= kDiagHasClock;
  d.clock_us = us;
  uint16_t diag = 0;
  if (board_.encoder_diagnostics(&diag)) d.flags |= kDiagHasEncoder;
  d.encoder_diag = diag;
  d.reserved = 0;
  d.q1_rad = q16(q1);
  d.step_status = static_cast<pr::ResultStatus>(step.status);
  d.step_ticks = step.ticks;
  d.step_q1_start_rad = q16(step.q1_start_q16);
  d.step_q1_end_rad = q16(step.q1_end_q16);
  reply(d);
}

void Core::on_open_loop_step(const pr::OpenLoopStep& m) {
  const float limit =
      ctl_.config().effort_limit_counts < static_cast<float>(pr::OPEN_LOOP_EFFORT_MAX_COUNTS)
          ? ctl_.config().effort_limit_counts
          : static_cast<float>(pr::OPEN_LOOP_EFFORT_MAX_COUNTS);
  if (!isfinite(m.effort_counts)) {
    reply_nack(nack::NOT_FINITE, 0);
    return;
  }
  if (!(fabsf(m.effort_counts) <= limit)) {
    reply_nack(nack::BAD_VALUE, 0, m.effort_counts);
    return;
  }
  if (m.duration_ms < 1 || m.duration_ms > pr::OPEN_LOOP_DURATION_MAX_MS) {
    reply_nack(nack::BAD_VALUE, 1, static_cast<float>(m.duration_ms));
    return;
  }
  // volatile: the float conversions stay out of the interrupts-off section below (~260 cycles
  // of float calls the compiler had moved into it)
  const volatile int32_t u_q8 =
      static_cast<int32_t>(lroundf(m.effort_counts * config_scale::effort_limit_counts));
  const float ticks_f =
      static_cast<float>(m.duration_ms) * info_.limits.loop_rate_hz * 0.001f + 0.5f;
  const volatile uint32_t ticks = ticks_f < 1.0f ? 1u : static_cast<uint32_t>(ticks_f);
  CommandReply r;
  {
    Lock lock(board_);
    r = ctl_.open_loop_step(u_q8, ticks);
  }
  reply_command(r);
}

void Core::on_get_result(const pr::GetResult& m) {
  EpisodeResult r;
  uint32_t n = 0;
  bool found;
  {
    Lock lock(board_);
    found = ctl_.result_number(m.episode_id, &n);
  }
  if (found) found = copy_posted_result(n, &r);  // not kept any more: unknown now
  if (found) {
    reply(to_wire(r, cmd_seq_));
  } else {
    reply_nack(nack::UNKNOWN_EPISODE);
  }
}

void Core::on_calib_read(const pr::CalibRead& m) {
  const Calibrator* cal = board_.calibrator();
  if (cal == nullptr) {
    reply_nack(nack::UNSUPPORTED);
    return;
  }
  const uint16_t size = cal->calib_blob_size();
  const uint16_t chunks =
      static_cast<uint16_t>((size + pr::CALIB_CHUNK_BYTES - 1) / pr::CALIB_CHUNK_BYTES);
  if (size == 0 || !cal->calibration_valid()) {
    reply_nack(nack::CALIB_INVALID);
    return;
  }
  if (m.chunk >= chunks) {
    reply_nack(nack::CALIB_SEQUENCE, static_cast<int16_t>(chunks));
    return;
  }
  pr::CalibData d;
  d.re_seq = cmd_seq_;
  d.chunk = m.chunk;
  d.chunks = chunks;
  const uint16_t off = static_cast<uint16_t>(m.chunk * pr::CALIB_CHUNK_BYTES);
  const uint16_t n = static_cast<uint16_t>(static_cast<uint32_t>(size - off) < pr::CALIB_CHUNK_BYTES
                                               ? size - off
                                               : pr::CALIB_CHUNK_BYTES);
  d.data_len = static_cast<uint8_t>(n);
  if (!cal->calib_blob_read(d.data, off, n)) {
    reply_nack(nack::CALIB_INVALID);
    return;
  }
  reply(d);
}

void Core::on_calib_write(const pr::CalibWrite& m) {
  Calibrator* cal = board_.calibrator();
  if (cal == nullptr) {
    reply_nack(nack::UNSUPPORTED);
    return;
  }
  const uint8_t st = locked_state();
  if (st != state::IDLE && st != state::FAULT) {
    reply_nack(nack::BUSY);
    return;
  }
  const bool first = m.chunk == 0;
  const bool in_order =
      first ? m.chunks > 0 : (m.chunk == calib_next_chunk_ && m.chunks == calib_chunks_);
  const bool last = m.chunk + 1u == m.chunks;
  const bool full_chunk = m.data_len == pr::CALIB_CHUNK_BYTES;
  if (!in_order || static_cast<size_t>(m.chunks) * pr::CALIB_CHUNK_BYTES > kCalibBlobMaxBytes ||
      (!last && !full_chunk)) {
    calib_next_chunk_ = 0;
    calib_chunks_ = 0;
    reply_nack(nack::CALIB_SEQUENCE, 0);  // the upload starts again at chunk 0
    return;
  }
  static_assert(sizeof m.data == pr::CALIB_CHUNK_BYTES &&
                    sizeof pr::CalibData{}.data == pr::CALIB_CHUNK_BYTES,
                "a calibration chunk is CALIB_CHUNK_BYTES");
  memcpy(calib_blob_ + m.chunk * pr::CALIB_CHUNK_BYTES, m.data, m.data_len);
  calib_chunks_ = m.chunks;
  calib_next_chunk_ = static_cast<uint16_t>(m.chunk + 1);
  if (!last) {
    reply_ack(false);
    return;
  }
  const uint16_t total = static_cast<uint16_t>(m.chunk * pr::CALIB_CHUNK_BYTES + m.data_len);
  calib_next_chunk_ = 0;
  calib_chunks_ = 0;
  const int rule = cal->calib_blob_write(calib_blob_, total);
  if (rule >= 0) {
    reply_nack(nack::CALIB_INVALID, static_cast<int16_t>(rule));
    return;
  }
  {
    Lock lock(board_);
    clear_no_calibration();
    ctl_.q1_restarted();  // the board re-zeroes q1 with a new table
  }
  reply_ack(false);
}

void Core::send_pending_events() {
  if (hello_pending_ && queue(make_hello(static_cast<uint16_t>(pr::RE_SEQ_UNSOLICITED))))
    hello_pending_ = false;

  uint32_t posted;
  EpisodeResult next_result;
  {
    Lock lock(board_);
    int32_t detail = 0;
    const uint32_t f = ctl_.take_new_faults(&detail);
    if (f) {
      faults_to_send_ |= f;
      fault_detail_q16_ = detail;
    }
    CalibOutcome o;
    if (ctl_.calib_done_pending(&o)) {
      calib_done_ = o;
      calib_done_to_send_ = true;
      if (o.result == calib_result::OK) clear_no_calibration();
    }
    posted = ctl_.results_posted();
    if (posted - results_sent_ > static_cast<uint32_t>(kKeptResults))
      results_sent_ = posted - kKeptResults;
  }
  // A result dropped while it was copied (kKeptResults newer ones posted since): the next poll
  // skips to the oldest kept one (above).
  if (posted != results_sent_ && !copy_posted_result(results_sent_, &next_result)) {
    posted = results_sent_;
  }
  if (faults_to_send_) {
    pr::Fault m;
    m.new_faults = faults_to_send_;
    {
      Lock lock(board_);
      m.faults = ctl_.faults();
      m.state = static_cast<pr::State>(ctl_.state());
    }
    m.detail_value = q16(fault_detail_q16_);
    if (queue(m)) faults_to_send_ = 0;
  }

  // Telemetry first (it belongs before its episode's result), while there is room to spare.
  TelemetrySample t;
  for (;;) {
    if (tx_free() < kTelemetryReserveBytes + pr::wire_bytes_max(pr::Telemetry::MAX_BYTES)) break;
    bool have;
    {
      Lock lock(board_);
      have = ctl_.telemetry_pop(&t);
    }
    if (!have) break;
    pr::Telemetry m;
    m.episode_id = t.episode_id;
    m.sample_index = t.sample_index;
    m.q1_rad = q16(t.q1_q16);
    m.q1_ref_rad = q16(t.q1_ref_q16);
    m.q2_cmd_rad = q16(t.q2_cmd_q16);
    m.u_counts = static_cast<float>(t.u_q8) * kQ8ToUnit;
    queue(m);
  }

  uint32_t tel_pending;
  {
    Lock lock(board_);
    tel_pending = ctl_.telemetry_pending();
  }
  while (posted != results_sent_ && tel_pending == 0) {
    if (!queue(to_wire(next_result, static_cast<uint16_t>(pr::RE_SEQ_UNSOLICITED)))) break;
    ++results_sent_;
    if (posted != results_sent_ && !copy_posted_result(results_sent_, &next_result)) break;
  }

  if (calib_done_to_send_) {
    pr::CalibDone m;
    m.result = static_cast<pr::CalibResult>(calib_done_.result);
    m.steps = calib_done_.steps;
    m.detail_value = calib_done_.detail_value;
    if (queue(m)) calib_done_to_send_ = false;
  }
}

void Core::poll() {
  // The boot HELLO is the device's frame 0, before the reply to anything (SPEC 5).
  if (hello_pending_ && queue(make_hello(static_cast<uint16_t>(pr::RE_SEQ_UNSOLICITED))))
    hello_pending_ = false;
  // Back-pressure (SPEC 5): read commands only while the reply of every frame the read can
  // complete fits the tx buffer; a read of n bytes completes at most 1 + (n - 1) / 10 frames
  // (a frame that gets a reply is >= 10 bytes on the wire). The rest waits in the board's
  // receive buffer (on USB the host is held back) and no reply is ever dropped.
  uint8_t buf[64];
  for (;;) {
    size_t room = tx_free() / kReplyWireMax;
    if (room == 0) {
      flush();
      room = tx_free() / kReplyWireMax;
      if (room == 0) {
        ++rx_held_polls_;
        break;
      }
    }
    size_t cap = 1 + (room - 1) * kMinReplyFrameWire;
    if (cap > sizeof buf) cap = sizeof buf;
    const size_t n = board_.serial_read(buf, cap);
    for (size_t i = 0; i < n; ++i) {
      const pr::DecodeStatus s = dec_.push(buf[i]);
      if (s == pr::DecodeStatus::FRAME_READY) handle_frame(dec_.frame());
    }
    if (n < cap) break;
  }
  send_pending_events();
  flush();
}

}  // namespace flaplab
