// Native unit tests of the firmware core: the episode state machine in ticks, safety (watchdog,
// limits, encoder, ESTOP, latching and clearing), exact integrals and telemetry decimation, and
// the protocol dispatch (dedupe, episode ids, length/type/version checks, BUSY, SET_CONFIG).
// Run by `make firmware-test`; prints "N passed, M failed" and exits non-zero on a failure.
#include <math.h>
#include <stdio.h>
#include <string.h>

#include <vector>

#include "board_conformance.h"
#include "calibration.h"
#include "core.h"
#include "protocol/protocol.h"
#include "sil_board.h"

using namespace flaplab;
namespace pr = flaplab::protocol;

// ---- a tiny test runner --------------------------------------------------------------------
namespace {
struct TestCase {
  const char* name;
  void (*fn)();
};
std::vector<TestCase>& registry() {
  static std::vector<TestCase> r;
  return r;
}
struct Registrar {
  Registrar(const char* n, void (*f)()) { registry().push_back({n, f}); }
};
int g_failures_in_test = 0;
#define TEST(name)                                 \
  static void name();                              \
  static Registrar registrar_##name(#name, &name); \
  static void name()
#define CHECK(cond)                                                              \
  do {                                                                           \
    if (!(cond)) {                                                               \
      ++g_failures_in_test;                                                      \
      fprintf(stderr, "  %s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
    }                                                                            \
  } while (0)
#define CHECK_EQ(a, b)                                                                            \
  do {                                                                                            \
    const long long va_ = static_cast<long long>(a), vb_ = static_cast<long long>(b);             \
    if (va_ != vb_) {                                                                             \
      ++g_failures_in_test;                                                                       \
      fprintf(stderr, "  %s:%d: CHECK_EQ failed: %s = %lld, %s = %lld\n", __FILE__, __LINE__, #a, \
              va_, #b, vb_);                                                                      \
    }                                                                                             \
  } while (0)

// ---- a fake board and a host around a Core ---------------------------------------------------
class FakeBoard final : public Board {
 public:
  bool read_q1(int32_t* q1) override {
    if (follow) q1_q16 += (ref_seen - q1_q16) / 2;  // a plant that tracks the reference well
    // Or a motor whose speed is the last effort times plant_gain (q16 rad per tick per count;
    // negative: it pushes the wrong way).
    q1_q16 += static_cast<int32_t>((static_cast<int64_t>(u_q8) * plant_gain) >> 8);
    // Or one with inertia: acceleration = effort * accel_q8 / 256 (q32 rad per tick^2).
    v_q32 += (static_cast<int64_t>(u_q8) * accel_q8) >> 8;
    q1_q16 += static_cast<int32_t>(v_q32 >> 16);
    q1_q16 += drift_q16;  // or turned by something else at a constant speed
    *q1 = q1_q16;
    return encoder_ok;
  }
  void write_q1_effort(int32_t u) override { u_q8 = u; }
  void write_q2_angle(int32_t q2) override { q2_q16 = q2; }
  size_t serial_read(uint8_t* buf, size_t cap) override {
    const size_t n = rx.size() < cap ? rx.size() : cap;
    if (n == 0) return 0;
    memcpy(buf, rx.data(), n);
    rx.erase(rx.begin(), rx.begin() + static_cast<long>(n));
    return n;
  }
  size_t serial_write(const uint8_t* buf, size_t n) override {
    if (answer_minus_one) return static_cast<size_t>(-1);  // a broken board's answer
    const size_t k = n < tx_room ? n : tx_room;
    tx.insert(tx.end(), buf, buf + k);
    return k;
  }
  bool clock_us(uint32_t* us) const override {
    *us = clock;
    return has_clock;
  }
  bool encoder_diagnostics(uint16_t* d) const override {
    *d = diag;
    return has_diag;
  }
  int32_t q1_q16 = 0;
  int32_t drift_q16 = 0;  // q16 rad per tick
  bool has_clock = false, has_diag = false;
  uint32_t clock = 0;
  uint16_t diag = 0;
  int32_t ref_seen = 0;
  bool follow = true;
  int32_t plant_gain = 0;
  int64_t accel_q8 = 0;
  int64_t v_q32 = 0;  // q16 rad per tick, q16
  bool encoder_ok = true;
  int32_t u_q8 = 0;
  int32_t q2_q16 = 0;
  size_t tx_room = static_cast<size_t>(-1);
  bool answer_minus_one = false;
  std::vector<uint8_t> rx, tx;
  // SIL_RESTART: a board that can start again keyed (the SIL does); off like a real board's
  bool can_restart = false;
  int restarts = 0;
  uint32_t restart_episode = 0, restart_attempt = 0;
  bool restart_supported() const override { return can_restart; }
  void restart(uint32_t episode, uint32_t attempt) override {
    ++restarts;
    restart_episode = episode;
    restart_attempt = attempt;
  }
};

struct Received {
  uint8_t type;
  uint16_t seq;
  std::vector<uint8_t> payload;
};

struct Rig {
  FakeBoard board;
  DeviceInfo info{1, {6500.0f, 3.14159265f, 1.57079633f, 200.0f}, 0.0f};
  Core core{board, info};
  pr::FrameDecoder dec;
  std::vector<Received> inbox;
  uint16_t seq = 0;
  std::vector<int32_t> u_log, ref_log;
  std::vector<uint8_t> state_log;

  Rig() {
    core.boot();
    core.poll();
    drain();
    inbox.clear();  // the boot HELLO
  }
  Controller& ctl() { return core.controller(); }

  template <class M>
  uint16_t send(const M& m, int forced_seq = -1, uint8_t version = pr::PROTOCOL_VERSION) {
    const uint16_t s = forced_seq >= 0 ? static_cast<uint16_t>(forced_seq) : seq++;
    uint8_t payload[M::MAX_BYTES > 0 ? M::MAX_BYTES : 1] = {};
    size_t len = 0;
    pr::pack(m, payload, sizeof payload, len);
    send_raw(static_cast<uint8_t>(M::TYPE), s, payload, len, version);
    return s;
  }
  void send_raw(uint8_t type, uint16_t s, const uint8_t* payload, size_t len,
                uint8_t version = pr::PROTOCOL_VERSION) {
    pr::Header h;
    h.version = version;
    h.type = type;
    h.seq = s;
    uint8_t buf[pr::MAX_WIRE_BYTES];
    const size_t n = pr::encode_frame(h, payload, len, buf, sizeof buf);
    board.rx.insert(board.rx.end(), buf, buf + n);
  }
  void drain() {
    for (uint8_t b : board.tx) {
      if (dec.push(b) == pr::DecodeStatus::FRAME_READY) {
        const pr::FrameView& f = dec.frame();
        inbox.push_back({f.header.type, f.header.seq,
                         std::vector<uint8_t>(f.payload, f.payload + f.payload_len)});
      }
    }
    board.tx.clear();
  }
  void run(uint32_t ticks, bool keepalive = true) {
    for (uint32_t i = 0; i < ticks; ++i) {
      if (keepalive && i % 500 == 0) send(pr::Ping{});
      const uint8_t st = ctl().state();  // the state this tick runs in
      core.tick();
      board.ref_seen = ctl().last().q1_ref_q16;
      u_log.push_back(board.u_q8);
      ref_log.push_back(ctl().last().q1_ref_q16);
      state_log.push_back(st);
      core.poll();
    }
    drain();
  }
  // Sends a command and returns the reply frame (the first frame with re_seq == its seq).
  template <class M>
  Received request(const M& m, int forced_seq = -1) {
    const uint16_t s = send(m, forced_seq);
    core.poll();
    drain();
    for (size_t i = 0; i < inbox.size(); ++i) {
      const Received& r = inbox[i];
      if (r.type == static_cast<uint8_t>(pr::MsgType::TELEMETRY) ||
          r.type == static_cast<uint8_t>(pr::MsgType::FAULT))
        continue;
      const size_t at =
          r.type == static_cast<uint8_t>(pr::MsgType::HELLO) ? 2 : 0;  // re_seq offset
      if (r.payload.size() >= at + 2 && pr::wire::get_u16(r.payload.data() + at) == s) {
        Received out = r;
        inbox.erase(inbox.begin() + static_cast<long>(i));
        return out;
      }
    }
    return Received{0, 0, {}};
  }
  template <class M>
  std::vector<M> take() {
    std::vector<M> out;
    std::vector<Received> rest;
    for (const Received& r : inbox) {
      if (r.type == static_cast<uint8_t>(M::TYPE)) {
        M m;
        pr::unpack(r.payload.data(), r.payload.size(), m);
        out.push_back(m);
      } else {
        rest.push_back(r);
      }
    }
    inbox = rest;
    return out;
  }
};

template <class M>
M as(const Received& r) {
  M m;
  CHECK(r.type == static_cast<uint8_t>(M::TYPE));
  pr::unpack(r.payload.data(), r.payload.size(), m);
  return m;
}

uint8_t nack_code(const Received& r) {
  if (r.type != static_cast<uint8_t>(pr::MsgType::NACK)) return 0;
  return static_cast<uint8_t>(as<pr::Nack>(r).code);
}

bool is_ack(const Received& r, bool* dup = nullptr) {
  if (r.type != static_cast<uint8_t>(pr::MsgType::ACK)) return false;
  if (dup) *dup = (as<pr::Ack>(r).flags & 1) != 0;
  return true;
}

pr::LoadTrajectory traj(uint32_t id, float f = 5.0f, uint8_t uhp = 1, uint8_t rp = 1) {
  pr::LoadTrajectory m;
  m.episode_id = id;
  m.frequency_hz = f;
  m.unrecorded_half_periods = uhp;
  m.recorded_periods = rp;
  m.q1_coeffs_rad[0] = 0.1f;
  m.q1_coeffs_rad[1] = 0.3f;  // a1
  m.q1_coeffs_rad[4] = 0.1f;  // b2
  m.q2_coeffs_rad[2] = 0.4f;  // b1
  return m;
}

// Shorter episodes for the tests: blend 0.1 s = 650 ticks.
void short_blend(Rig& r, uint16_t decimation = 65) {
  Config c = r.core.default_config();
  c.blend_s = 0.1f;
  c.telemetry_decimation = decimation;
  CHECK(is_ack(r.request(config_to_set_config(c))));
}

size_t count_state(const std::vector<uint8_t>& log, uint8_t s) {
  size_t n = 0;
  for (uint8_t x : log) n += x == s;
  return n;
}

}  // namespace

// =============================================================================================
// Episode timeline

TEST(an_episode_blends_settles_and_records_for_exactly_the_ticks_of_rule_10) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1, 5.0f, 1, 2))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(650 + 650 + 2600 + 100);
  // period 1300 ticks at 5 Hz: blend 650, settle round(1 * 1300 / 2) = 650, record 2 * 1300.
  CHECK_EQ(count_state(r.state_log, state::BLEND), 650);
  CHECK_EQ(count_state(r.state_log, state::SETTLE), 650);
  CHECK_EQ(count_state(r.state_log, state::RECORD), 2600);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 1);
  if (!res.empty()) {
    CHECK_EQ(res[0].episode_id, 1);
    CHECK_EQ(res[0].sample_count, 2600);
    CHECK_EQ(res[0].episode_ticks, 650 + 650 + 2600);
    CHECK(res[0].status == pr::ResultStatus::COMPLETE);
    CHECK_EQ(res[0].re_seq, 0xFFFF);
  }
  CHECK_EQ(r.ctl().state(), state::HOLD);
}

TEST(settle_ticks_round_half_periods_and_zero_skips_settle) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(
      r.request(traj(1, 3.0f, 3, 1))));  // period round(6500/3) = 2167, settle 3250.5 -> 3251
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(650 + 3251 + 2167 + 10);
  CHECK_EQ(count_state(r.state_log, state::SETTLE), 3251);
  CHECK_EQ(count_state(r.state_log, state::RECORD), 2167);
  Rig z;
  short_blend(z);
  CHECK(is_ack(z.request(traj(1, 5.0f, 0, 1))));
  CHECK(is_ack(z.request(pr::Start{})));
  z.run(650 + 1300 + 5);
  CHECK_EQ(count_state(z.state_log, state::SETTLE), 0);
  CHECK_EQ(count_state(z.state_log, state::RECORD), 1300);
}

TEST(the_phase_is_zero_on_the_first_record_tick) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1, 5.0f, 1, 1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(650 + 650 + 1);
  // At theta = 0: q1 = a0 + a1 = 0.4 rad.
  CHECK_EQ(r.state_log.back(), state::RECORD);
  CHECK_EQ(r.state_log[r.state_log.size() - 2], state::SETTLE);
  CHECK(abs(r.ref_log.back() - static_cast<int32_t>(0.4 * 65536)) <= 3);
  CHECK(abs(r.ref_log[r.ref_log.size() - 2] - static_cast<int32_t>(0.4 * 65536)) > 3);
}

TEST(the_reference_never_steps_through_blend_chaining_and_stop) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1, 5.0f, 1, 1))));
  CHECK(is_ack(r.request(traj(2, 2.0f, 0, 1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(3000);
  CHECK(is_ack(r.request(pr::Stop{})));
  r.run(1000);
  CHECK_EQ(r.ctl().state(), state::IDLE);
  // Largest per-tick change: trajectories move at most ~|q'|max / rate; no jumps.
  int32_t worst = 0;
  for (size_t i = 1; i < r.ref_log.size(); ++i)
    worst = std::max(worst, abs(r.ref_log[i] - r.ref_log[i - 1]));
  // 5 Hz, a1 0.3 + b2 0.1: |q'| <= 2 pi 5 (0.3 + 0.2) = 15.7 rad/s -> 0.0024 rad/tick = 158 q16.
  CHECK(worst < 200);
  CHECK_EQ(r.ref_log.back(), 0);
}

TEST(the_next_queued_episode_starts_when_the_recorded_window_ends) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(traj(2))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(2 * (650 + 650 + 1300) + 10);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 2);
  CHECK_EQ(count_state(r.state_log, state::BLEND), 1300);
  CHECK_EQ(count_state(r.state_log, state::RECORD), 2600);
  // After the first RECORD window the next tick is BLEND (no HOLD between chained episodes).
  size_t i = 0;
  while (r.state_log[i] != state::RECORD) ++i;
  while (r.state_log[i] == state::RECORD) ++i;
  CHECK_EQ(r.state_log[i], state::BLEND);
  CHECK_EQ(r.ctl().state(), state::HOLD);
}

TEST(a_trajectory_loaded_in_hold_starts_at_once) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(2700);
  CHECK_EQ(r.ctl().state(), state::HOLD);
  CHECK(is_ack(r.request(traj(2))));
  r.run(1);
  CHECK_EQ(r.ctl().state(), state::BLEND);
  CHECK_EQ(r.ctl().active_episode_id(), 2);
}

TEST(stop_aborts_clears_the_queue_and_blends_to_rest_then_idle) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(traj(2))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(1500);  // recording
  r.state_log.clear();
  CHECK(is_ack(r.request(pr::Stop{})));
  r.run(700);
  CHECK_EQ(count_state(r.state_log, state::STOPPING), 650);
  CHECK_EQ(r.ctl().state(), state::IDLE);
  CHECK_EQ(r.ctl().queued(), 0);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 1);
  if (!res.empty()) CHECK(res[0].status == pr::ResultStatus::ABORTED);
}

TEST(stop_in_the_middle_of_a_blend_continues_from_the_blended_reference) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(300);
  CHECK_EQ(r.ctl().state(), state::BLEND);
  CHECK(is_ack(r.request(pr::Stop{})));
  r.run(700);
  int32_t worst = 0;
  for (size_t i = 1; i < r.ref_log.size(); ++i)
    worst = std::max(worst, abs(r.ref_log[i] - r.ref_log[i - 1]));
  CHECK(worst < 200);
  CHECK_EQ(r.ctl().state(), state::IDLE);
}

TEST(a_start_in_the_soft_stop_after_clearing_begins_the_next_episode_from_it_without_a_step) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(1000);  // recording
  r.board.follow = false;
  r.board.q1_q16 -= static_cast<int32_t>(1.2 * 65536);  // error > 1 rad: TRACKING_LIMIT
  r.run(2);
  CHECK_EQ(r.ctl().state(), state::FAULT);
  CHECK_EQ(r.ctl().faults(), fault::TRACKING_LIMIT);
  r.board.q1_q16 = r.ctl().last().q1_ref_q16;  // the loop has the wing back
  r.board.follow = true;
  r.run(100);
  CHECK_EQ(nack_code(r.request(traj(2))), nack::FAULT_ACTIVE);  // nothing is loaded in FAULT
  pr::ClearFaults cf;
  cf.mask = 0xFFFFFFFFu;
  CHECK(is_ack(r.request(cf)));
  CHECK_EQ(r.ctl().state(), state::STOPPING);  // the soft stop blends on
  CHECK(is_ack(r.request(traj(2))));           // queued, not started
  r.run(50);
  CHECK_EQ(r.ctl().state(), state::STOPPING);
  CHECK_EQ(r.ctl().queued(), 1);
  CHECK(r.ctl().last().q1_ref_q16 != 0);  // still blending to rest
  const int32_t held = r.ctl().last().q1_ref_q16;
  r.ref_log.clear();
  r.state_log.clear();
  CHECK(is_ack(r.request(pr::Start{})));
  CHECK_EQ(r.ctl().state(), state::BLEND);
  r.run(1);
  CHECK_EQ(r.ref_log[0], held);  // from the point the stop blend had reached
  r.run(3000);
  int32_t worst = 0;
  for (size_t i = 1; i < r.ref_log.size(); ++i)
    worst = std::max(worst, abs(r.ref_log[i] - r.ref_log[i - 1]));
  CHECK(worst < 200);  // no step
  CHECK_EQ(count_state(r.state_log, state::BLEND), 650);
  CHECK_EQ(count_state(r.state_log, state::IDLE), 0);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 2);
  if (res.size() == 2) {
    CHECK(res[0].status == pr::ResultStatus::FAULTED);
    CHECK_EQ(res[0].fault_bits, fault::TRACKING_LIMIT);
    CHECK(res[1].status == pr::ResultStatus::COMPLETE);
    CHECK_EQ(res[1].episode_id, 2);
  }
}

TEST(an_episode_started_from_the_soft_stop_is_guarded_as_any_blend) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(1000);
  CHECK(is_ack(r.request(pr::Stop{})));  // a STOP's STOPPING accepts a START too
  r.run(10);
  CHECK_EQ(r.ctl().state(), state::STOPPING);
  CHECK_EQ(nack_code(r.request(pr::Start{})), nack::NOTHING_LOADED);
  CHECK(is_ack(r.request(traj(2))));
  CHECK(is_ack(r.request(pr::Start{})));
  CHECK_EQ(r.ctl().state(), state::BLEND);
  CHECK_EQ(nack_code(r.request(pr::Start{})), nack::BUSY);  // moving
  r.run(100);
  r.board.follow = false;
  r.board.q1_q16 = static_cast<int32_t>(-1.5 * 65536);  // the tracking limit in its BLEND
  r.run(2);
  CHECK_EQ(r.ctl().state(), state::FAULT);
  CHECK(r.ctl().faults() & fault::TRACKING_LIMIT);
  CHECK_EQ(nack_code(r.request(pr::Start{})), nack::FAULT_ACTIVE);
  r.board.follow = true;
  pr::ClearFaults cf;
  cf.mask = 0xFFFFFFFFu;
  r.board.q1_q16 = r.ctl().last().q1_ref_q16;
  r.run(2);
  CHECK(is_ack(r.request(cf)));
  CHECK_EQ(r.ctl().state(), state::STOPPING);
  CHECK(is_ack(r.request(traj(3, 1.0f))));  // 1.6 s long
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(4000, false);  // the host goes silent: the watchdog (500 ms) fires in its episode
  CHECK(r.ctl().faults() & fault::WATCHDOG);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 3);
  if (res.size() == 3) {
    CHECK(res[0].status == pr::ResultStatus::ABORTED);
    CHECK(res[1].status == pr::ResultStatus::FAULTED);
    CHECK(res[2].status == pr::ResultStatus::FAULTED);
    CHECK_EQ(res[2].episode_id, 3);
  }
}

TEST(a_load_in_stopping_waits_for_start_and_the_stop_still_ends_in_idle) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(1000);
  CHECK(is_ack(r.request(pr::Stop{})));
  CHECK(is_ack(r.request(traj(2))));
  r.run(700);
  CHECK_EQ(r.ctl().state(), state::IDLE);  // the stop blend ended, nothing started
  CHECK_EQ(r.ctl().queued(), 1);
  CHECK(is_ack(r.request(pr::Start{})));
  CHECK_EQ(r.ctl().state(), state::BLEND);
}

// =============================================================================================
// Integrals and telemetry

TEST(result_sums_are_the_exact_integer_sums_of_u_over_record_ticks) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(7))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(650 + 650 + 1300 + 5);
  int64_t sa = 0, s = 0, s2 = 0;
  for (size_t i = 0; i < r.u_log.size(); ++i) {
    if (r.state_log[i] != state::RECORD) continue;
    const int64_t u = r.u_log[i];
    sa += u < 0 ? -u : u;
    s += u;
    s2 += u * u;
  }
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 1);
  if (!res.empty()) {
    CHECK(sa > 0);
    CHECK_EQ(res[0].sum_abs_u_q8, sa);
    CHECK_EQ(res[0].sum_u_q8, s);
    CHECK_EQ(res[0].sum_u2_q16, s2);
  }
}

TEST(telemetry_comes_every_decimation_record_ticks_from_index_zero) {
  Rig r;
  short_blend(r, 100);
  CHECK(is_ack(r.request(traj(3))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(650 + 650 + 1300 + 5);
  auto tel = r.take<pr::Telemetry>();
  CHECK_EQ(tel.size(), 13);  // 0, 100, ..., 1200
  for (size_t i = 0; i < tel.size(); ++i) {
    CHECK_EQ(tel[i].sample_index, 100 * i);
    CHECK_EQ(tel[i].episode_id, 3);
  }
  auto res = r.take<pr::EpisodeResult>();
  if (!res.empty()) CHECK_EQ(res[0].telemetry_sent, 13);
  Rig off;
  short_blend(off, 0);
  CHECK(is_ack(off.request(traj(3))));
  CHECK(is_ack(off.request(pr::Start{})));
  off.run(2700);
  CHECK_EQ(off.take<pr::Telemetry>().size(), 0);
}

TEST(telemetry_is_dropped_and_counted_when_the_link_is_full_and_the_rest_arrives_later) {
  Rig r;
  short_blend(r, 1);  // one sample per tick
  CHECK(is_ack(r.request(traj(3))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.board.tx_room = 0;  // the host stopped reading
  r.run(650 + 650 + 1300 + 5);
  r.board.tx_room = static_cast<size_t>(-1);
  r.run(20);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 1);
  if (!res.empty()) {
    CHECK(res[0].telemetry_dropped > 1000);
    CHECK_EQ(res[0].telemetry_sent + res[0].telemetry_dropped, 1300);
    CHECK_EQ(r.take<pr::Telemetry>().size(), res[0].telemetry_sent);
  }
  auto st = as<pr::Status>(r.request(pr::GetStatus{}));
  CHECK(st.telemetry_dropped > 1000);
}

// =============================================================================================
// Safety

TEST(the_watchdog_fires_after_watchdog_ms_without_a_frame_while_moving_only) {
  Rig r;
  short_blend(r);
  r.run(5000, false);  // IDLE: no watchdog
  CHECK_EQ(r.ctl().faults(), 0);
  CHECK(is_ack(r.request(traj(1, 1.0f))));  // long enough to be recording at the timeout
  CHECK(is_ack(r.request(pr::Start{})));
  r.state_log.clear();
  r.run(3250, false);  // 500 ms = 3250 ticks without a frame: still fine
  CHECK_EQ(r.ctl().faults(), 0);
  r.run(1, false);
  CHECK_EQ(r.ctl().faults(), fault::WATCHDOG);
  CHECK_EQ(r.ctl().state(), state::FAULT);
  auto f = r.take<pr::Fault>();
  CHECK_EQ(f.size(), 1);
  if (!f.empty()) CHECK_EQ(f[0].new_faults, fault::WATCHDOG);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 1);
  if (!res.empty()) CHECK(res[0].status == pr::ResultStatus::FAULTED);
  // Soft stop: effort stays on while the reference blends to rest.
  r.run(700, false);
  CHECK_EQ(r.ref_log.back(), 0);
  CHECK_EQ(r.ctl().state(), state::FAULT);
}

TEST(faults_latch_until_cleared_and_block_start) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(100);
  r.board.follow = false;
  r.board.q1_q16 = static_cast<int32_t>(3.2 * 65536);  // beyond q1_limit (pi)
  r.run(2);
  CHECK(r.ctl().faults() & fault::POSITION_LIMIT);
  CHECK_EQ(r.ctl().state(), state::FAULT);
  CHECK(r.ctl().faults() & fault::RUNAWAY);  // beyond the hard limit (pi) too: level 2
  CHECK_EQ(r.board.u_q8, 0);                 // the current is cut, not a soft stop
  r.board.q1_q16 = 0;
  r.board.follow = true;
  r.run(700);
  CHECK(r.ctl().faults() & fault::POSITION_LIMIT);              // sticky
  CHECK_EQ(nack_code(r.request(traj(2))), nack::FAULT_ACTIVE);  // nothing is loaded in FAULT
  CHECK_EQ(nack_code(r.request(pr::Start{})), nack::FAULT_ACTIVE);
  pr::ClearFaults cf;
  cf.mask = fault::TRACKING_LIMIT;  // not the one latched
  CHECK(is_ack(r.request(cf)));
  CHECK_EQ(r.ctl().state(), state::FAULT);
  cf.mask = 0xFFFFFFFFu;
  CHECK(is_ack(r.request(cf)));
  CHECK_EQ(r.ctl().faults(), 0);
  CHECK_EQ(r.ctl().state(), state::IDLE);
  CHECK(is_ack(r.request(traj(2))));
  CHECK(is_ack(r.request(pr::Start{})));
}

TEST(a_tracking_error_beyond_the_limit_latches_tracking_limit) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(200);
  r.board.follow = false;
  r.board.q1_q16 = static_cast<int32_t>(-1.5 * 65536);  // error > 1 rad
  r.run(2);
  CHECK(r.ctl().faults() & fault::TRACKING_LIMIT);
  CHECK_EQ(r.ctl().state(), state::FAULT);
  CHECK(r.board.u_q8 != 0);  // level 1: a soft stop, the loop still drives q1 back
  CHECK(!(r.ctl().faults() & fault::RUNAWAY));
}

TEST(a_motor_pushing_the_wrong_way_in_an_episode_is_cut_in_the_soft_stop_that_follows) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(200);
  r.board.follow = false;
  r.board.plant_gain = -1;  // the table of another motor: the effort moves q1 the wrong way
  r.run(3000);
  CHECK(r.ctl().faults() & fault::TRACKING_LIMIT);  // first the soft stop ...
  CHECK(r.ctl().faults() & fault::RUNAWAY);         // ... then the cut
  CHECK_EQ(r.board.u_q8, 0);
}

TEST(a_motor_without_a_hold_on_q1_is_cut_in_the_soft_stop_before_it_counts_as_a_stall) {
  // Swapped coils or another motor's table: the saturated effort moves nothing (q1 stuck) while
  // the soft stop's reference blends away from it, |e| growing: not a loop braking a swing.
  Rig r;
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(7000);  // into RECORD: the soft stop blends the running trajectory to rest
  r.board.follow = false;
  r.board.q1_q16 = static_cast<int32_t>(-1.5 * 65536);  // error > 1 rad: TRACKING_LIMIT
  uint32_t ticks = 0;
  while (!(r.ctl().faults() & fault::RUNAWAY) && ticks < 6500) {
    r.run(1);
    ++ticks;
  }
  CHECK(r.ctl().faults() & fault::TRACKING_LIMIT);
  CHECK(r.ctl().faults() & fault::RUNAWAY);
  CHECK(ticks < 6500);  // within the 1 s soft stop, long before kStallS
  CHECK_EQ(r.board.u_q8, 0);
}

TEST(a_healthy_loop_braking_a_swing_in_the_soft_stop_is_not_cut) {
  // A motor with inertia that the effort speeds up its way; the wing swings off after a
  // TRACKING_LIMIT and the soft stop's reference moves too: the loop brakes it, uncut.
  Rig r;
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(200);
  r.board.follow = false;
  r.board.accel_q8 = 138;  // ~156 rad/s^2 at the 115-count limit
  r.board.q1_q16 = static_cast<int32_t>(-1.0 * 65536);
  r.board.v_q32 = static_cast<int64_t>(-12.0 / 6500.0 * 65536.0 * 65536.0);  // 12 rad/s away
  r.run(13000);
  CHECK(r.ctl().faults() & fault::TRACKING_LIMIT);
  CHECK(!(r.ctl().faults() & fault::RUNAWAY));
  CHECK(r.board.q1_q16 < 6554 && r.board.q1_q16 > -6554);  // back within 0.1 rad of rest
}

TEST(a_motor_pushing_the_wrong_way_is_cut_by_the_runaway_detector_even_at_rest) {
  Rig r;
  r.board.follow = false;
  r.board.plant_gain = -1;  // reversed: every count of effort moves q1 the other way
  r.board.q1_q16 = 655;     // 0.01 rad off the rest: the hold loop pushes, q1 runs away
  const uint32_t window = static_cast<uint32_t>(kRunawayWindowS * 6500.0f + 0.5f);
  uint32_t ticks = 0;
  while (!(r.ctl().faults() & fault::RUNAWAY) && ticks < 3 * window) {
    r.run(1);
    ++ticks;
  }
  CHECK(r.ctl().faults() & fault::RUNAWAY);
  CHECK(ticks <= window + 50);  // within one window of saturating (a few ticks to saturate)
  CHECK_EQ(r.ctl().state(), state::FAULT);
  CHECK_EQ(r.board.u_q8, 0);
  r.run(100);
  CHECK_EQ(r.board.u_q8, 0);  // stays cut until cleared
}

TEST(a_loop_braking_a_fast_swing_away_from_rest_is_not_a_runaway) {
  Rig r;
  r.board.follow = false;
  r.board.accel_q8 = 138;  // ~156 rad/s^2 at the 115-count limit
  r.board.v_q32 = static_cast<int64_t>(12.0 / 6500.0 * 65536.0 * 65536.0);  // 12 rad/s away
  r.run(2000);
  CHECK(!(r.ctl().faults() & fault::RUNAWAY));
}

TEST(a_motor_with_inertia_pushing_the_wrong_way_is_cut) {
  Rig r;
  r.board.follow = false;
  r.board.accel_q8 = -138;
  r.board.q1_q16 = 655;
  r.run(2000);
  CHECK(r.ctl().faults() & fault::RUNAWAY);
  CHECK_EQ(r.board.u_q8, 0);
}

TEST(an_effort_saturated_for_two_seconds_at_rest_is_a_stall_and_cut) {
  Rig r;
  r.board.follow = false;                              // the motor moves nothing
  r.board.q1_q16 = static_cast<int32_t>(0.5 * 65536);  // held off the rest
  r.run(static_cast<uint32_t>(kStallS * 6500.0f) - 100);
  CHECK_EQ(r.ctl().faults(), 0);
  r.run(200);
  CHECK(r.ctl().faults() & fault::RUNAWAY);
  CHECK_EQ(r.board.u_q8, 0);
}

TEST(a_shaft_turned_by_hand_on_a_board_without_a_calibration_table_is_no_runaway) {
  Rig r;
  r.ctl().latch_from_loop(fault::NO_CALIBRATION);  // as Core does at boot without a table
  r.board.follow = false;
  r.board.q1_q16 = static_cast<int32_t>(0.5 * 65536);  // turned away and held
  r.run(static_cast<uint32_t>(kStallS * 6500.0f) + 1000);
  r.board.q1_q16 = static_cast<int32_t>(4.0 * 65536);  // past the hard limit
  r.run(10);
  CHECK_EQ(r.ctl().faults() & fault::RUNAWAY, 0);
}

// The load's copy runs outside the lock (Core::on_load_trajectory): a fault that clears the queue
// between the check and the publish must not leave a hole or a stale slot.
TEST(a_load_whose_queue_was_cleared_between_check_and_publish_is_queued_once_in_a_free_slot) {
  Rig r;
  CompiledTrajectory t;
  t.period_ticks = 1300;
  t.record_ticks = 1300;
  t.episode_id = 1;
  CHECK(!r.ctl().load(t).nack);  // queued: loaded 1
  t.episode_id = 2;
  Controller::LoadTicket ticket;
  CHECK(!r.ctl().load_check(2, &ticket).nack);
  r.ctl().latch_from_loop(fault::WATCHDOG);  // as a tick's fault would: the queue is cleared
  r.ctl().load_fill(ticket, t);
  const CommandReply pub = r.ctl().load_publish(ticket, t);
  CHECK(!pub.nack && !pub.duplicate);
  Controller::LoadTicket probe;
  CHECK(r.ctl().load_check(2, &probe).duplicate);   // queued ...
  CHECK(!r.ctl().load_check(1, &probe).duplicate);  // ... and the cleared one is gone
  t.episode_id = 3;
  CHECK(!r.ctl().load(t).nack);
  t.episode_id = 4;
  CHECK_EQ(r.ctl().load(t).nack, nack::QUEUE_FULL);  // exactly two queued: 2 and 3
}

TEST(a_saturated_effort_that_closes_the_error_is_not_a_runaway) {
  Rig r;
  r.board.follow = false;
  r.board.plant_gain = 1;                              // slow but the right way
  r.board.q1_q16 = static_cast<int32_t>(2.5 * 65536);  // 2.5 rad off: saturated for > 2 windows
  r.run(1000);
  CHECK(r.ctl().last().saturated);  // still saturated after 1.5 windows
  r.run(3000);
  CHECK_EQ(r.ctl().faults(), 0);
  CHECK(r.board.q1_q16 < 3277 && r.board.q1_q16 > -3277);  // back within 0.05 rad of rest
}

TEST(three_bad_encoder_frames_in_a_row_latch_encoder_and_cut_the_effort) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(200);
  CHECK(r.u_log.back() != 0);  // blending: the loop drives
  r.board.encoder_ok = false;
  r.run(1);
  CHECK_EQ(r.u_log.back(), 0);  // a bad frame: no effort on that tick (issue 11 §3)
  r.run(1);
  CHECK_EQ(r.ctl().faults(), 0);  // isolated errors are counted, not latched
  r.board.encoder_ok = true;
  r.run(1);
  r.board.encoder_ok = false;
  r.run(3);
  CHECK(r.ctl().faults() & fault::ENCODER);
  CHECK_EQ(r.u_log.back(), 0);
  r.run(10);
  CHECK_EQ(r.u_log.back(), 0);
  auto st = as<pr::Status>(r.request(pr::GetStatus{}));
  CHECK_EQ(st.encoder_errors, 5 + 10);
}

TEST(estop_cuts_the_effort_at_once_and_aborts_the_episode) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(traj(2))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(1000);
  CHECK(is_ack(r.request(pr::Estop{})));
  r.run(1);
  CHECK_EQ(r.u_log.back(), 0);
  CHECK_EQ(r.ctl().state(), state::FAULT);
  CHECK_EQ(r.ctl().faults(), fault::ESTOP);
  CHECK_EQ(r.ctl().queued(), 0);
  auto res = r.take<pr::EpisodeResult>();
  CHECK_EQ(res.size(), 1);
  if (!res.empty()) CHECK(res[0].status == pr::ResultStatus::ABORTED);
}

TEST(a_loop_overrun_is_counted_and_latched) {
  Rig r;
  r.ctl().note_loop_overrun();
  r.run(1);
  CHECK(r.ctl().faults() & fault::LOOP_OVERRUN);
  CHECK_EQ(as<pr::Status>(r.request(pr::GetStatus{})).loop_overruns, 1);
}

// =============================================================================================
// Protocol dispatch

TEST(a_repeated_frame_is_not_executed_again_and_its_ack_says_duplicate) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  const uint16_t s = r.seq;
  bool dup = true;
  CHECK(is_ack(r.request(traj(2), s), &dup));
  CHECK(!dup);
  CHECK_EQ(r.ctl().queued(), 2);
  CHECK(is_ack(r.request(traj(2), s), &dup));  // host retry: same seq, same bytes
  CHECK(dup);
  CHECK_EQ(r.ctl().queued(), 2);
  // The re-sent reply is a new frame: its device seq moved on.
  CHECK(is_ack(r.request(pr::Start{}, s)));  // same seq, different frame: executed
  CHECK_EQ(r.ctl().state(), state::BLEND);
}

TEST(a_retried_query_is_answered_from_the_cache_with_its_duplicate_marker) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(traj(1, 5.0f, 0, 1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(650 + 1300 + 2);  // episode 1 done: HOLD
  pr::GetResult g;
  g.episode_id = 1;
  const pr::Ping ping{};
  // Each query, then the identical frame again after 100 ticks: the first try's reply, marked.
  const uint16_t s_status = r.seq;
  const pr::Status st1 = as<pr::Status>(r.request(pr::GetStatus{}));
  r.run(100, false);  // no frame in between (HOLD's watchdog is 500 ms)
  const pr::Status st2 = as<pr::Status>(r.request(pr::GetStatus{}, s_status));
  CHECK_EQ(st1.flags, 0);
  CHECK_EQ(st2.flags, 1);
  CHECK_EQ(st2.uptime_ms, st1.uptime_ms);  // of the first try: not executed again
  CHECK_EQ(st2.re_seq, s_status);
  const uint16_t s_ping = r.seq;
  const pr::Pong p1 = as<pr::Pong>(r.request(ping));
  r.run(100, false);
  const pr::Pong p2 = as<pr::Pong>(r.request(ping, s_ping));
  CHECK_EQ(p1.flags, 0);
  CHECK_EQ(p2.flags, 1);
  CHECK_EQ(p2.uptime_ms, p1.uptime_ms);
  const uint16_t s_info = r.seq;
  const pr::Hello h1 = as<pr::Hello>(r.request(pr::GetInfo{}));
  const pr::Hello h2 = as<pr::Hello>(r.request(pr::GetInfo{}, s_info));
  CHECK_EQ(h2.flags, h1.flags | 2);  // bit1: duplicate; bit0 (calibration valid) kept
  const uint16_t s_cfg = r.seq;
  CHECK_EQ(as<pr::Config>(r.request(pr::GetConfig{})).flags, 0);
  CHECK_EQ(as<pr::Config>(r.request(pr::GetConfig{}, s_cfg)).flags, 1);
  const uint16_t s_res = r.seq;
  const pr::EpisodeResult e1 = as<pr::EpisodeResult>(r.request(g));
  const pr::EpisodeResult e2 = as<pr::EpisodeResult>(r.request(g, s_res));
  CHECK_EQ(e1.flags, 0);
  CHECK_EQ(e2.flags, 1);
  CHECK_EQ(e2.sum_abs_u_q8, e1.sum_abs_u_q8);
  // A new seq is a new query: answered afresh.
  const pr::Status st3 = as<pr::Status>(r.request(pr::GetStatus{}));
  CHECK_EQ(st3.flags, 0);
  CHECK(st3.uptime_ms > st1.uptime_ms);
  CHECK_EQ(st3.replies_dropped, 0u);
}

TEST(status_counts_the_replies_dropped_and_the_host_bytes_the_board_dropped) {
  Rig r;
  r.board.tx_room = 0;  // a board that takes nothing: replies pile up in the core's buffer
  for (int i = 0; i < 200; ++i) r.send(pr::Ping{});
  for (int i = 0; i < 50; ++i) r.core.poll();
  CHECK(r.core.rx_held_polls() > 0);       // reading waited for room: replies deferred ...
  CHECK_EQ(r.core.replies_dropped(), 0u);  // ... never dropped
  r.board.tx_room = static_cast<size_t>(-1);
  for (int i = 0; i < 400; ++i) r.core.poll();
  r.drain();
  CHECK_EQ(r.take<pr::Pong>().size(), 200u);
  const pr::Status st = as<pr::Status>(r.request(pr::GetStatus{}));
  CHECK(st.rx_held_polls > 0);
  CHECK_EQ(st.replies_dropped, 0u);
  CHECK_EQ(st.rx_bytes_dropped, 0u);  // the fake board's buffer never overflows
}

TEST(sil_restart_is_unsupported_on_a_board_busy_in_an_episode_and_else_starts_again_at_rest) {
  Rig r;
  short_blend(r);
  pr::SilRestart m;
  m.episode = 7;
  m.attempt = 2;
  CHECK_EQ(nack_code(r.request(m)), nack::UNSUPPORTED);  // a real board has no such thing
  CHECK_EQ(r.board.restarts, 0);
  r.board.can_restart = true;
  CHECK(is_ack(r.request(traj(3, 5.0f, 0, 1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(10);
  CHECK_EQ(nack_code(r.request(m)), nack::BUSY);  // an episode runs
  r.run(650 + 1300);                              // done: HOLD
  CHECK_EQ(r.ctl().state(), state::HOLD);
  CHECK(is_ack(r.request(m)));
  CHECK_EQ(r.board.restarts, 1);
  CHECK_EQ(r.board.restart_episode, 7u);
  CHECK_EQ(r.board.restart_attempt, 2u);
  CHECK_EQ(r.ctl().state(), state::IDLE);
  CHECK_EQ(r.ctl().faults(), 0u);
  // The device's memory stays: the kept result, and ids above it only.
  pr::GetResult g;
  g.episode_id = 3;
  CHECK_EQ(as<pr::EpisodeResult>(r.request(g)).episode_id, 3u);
  CHECK_EQ(nack_code(r.request(traj(3))), 0);  // a known id: the duplicate ACK
  CHECK_EQ(nack_code(r.request(traj(2))), nack::EPISODE_STALE);
  // A latched fault does not stop a restart (it is cleared with everything else).
  r.ctl().latch_from_loop(1u << 3);
  CHECK_EQ(r.ctl().state(), state::FAULT);
  CHECK(is_ack(r.request(m)));
  CHECK_EQ(r.ctl().faults(), 0u);
  CHECK_EQ(r.ctl().state(), state::IDLE);
}

TEST(episode_ids_are_idempotent_stale_ids_refused_and_the_queue_bounded) {
  Rig r;
  short_blend(r);
  bool dup = false;
  CHECK(is_ack(r.request(traj(10)), &dup));
  CHECK(!dup);
  CHECK(is_ack(r.request(traj(10)), &dup));  // new seq, same id: nothing queued
  CHECK(dup);
  CHECK_EQ(r.ctl().queued(), 1);
  CHECK_EQ(nack_code(r.request(traj(9))), nack::EPISODE_STALE);
  CHECK(is_ack(r.request(traj(11))));
  CHECK_EQ(nack_code(r.request(traj(12))), nack::QUEUE_FULL);
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(3000);                               // episode 10 done, 11 running
  CHECK(is_ack(r.request(traj(10)), &dup));  // among the kept results
  CHECK(dup);
  CHECK(is_ack(r.request(traj(11)), &dup));  // running
  CHECK(dup);
}

TEST(get_result_serves_the_last_four_results) {
  Rig r;
  short_blend(r);
  CHECK(is_ack(r.request(pr::Start{})) == false);
  for (uint32_t id = 1; id <= 5; ++id) {
    CHECK(is_ack(r.request(traj(id, 5.0f, 0, 1))));
    if (id == 1) CHECK(is_ack(r.request(pr::Start{})));
    r.run(650 + 1300 + 2);
  }
  pr::GetResult g;
  g.episode_id = 1;
  CHECK_EQ(nack_code(r.request(g)), nack::UNKNOWN_EPISODE);
  for (uint32_t id = 2; id <= 5; ++id) {
    g.episode_id = id;
    const Received rep = r.request(g);
    const pr::EpisodeResult m = as<pr::EpisodeResult>(rep);
    CHECK_EQ(m.episode_id, id);
    CHECK_EQ(m.sample_count, 1300);
    CHECK(m.re_seq != 0xFFFF);
  }
}

TEST(malformed_commands_get_bad_length_unknown_type_and_bad_version) {
  Rig r;
  uint8_t junk[8] = {1, 2, 3, 4, 5, 6, 7, 8};
  r.send_raw(static_cast<uint8_t>(pr::MsgType::PING), 40, junk, 3);
  r.send_raw(0x7E, 41, nullptr, 0);
  r.send_raw(static_cast<uint8_t>(pr::MsgType::HELLO), 42, nullptr, 0);  // device-direction type
  r.send_raw(static_cast<uint8_t>(pr::MsgType::PING), 43, junk, 4,
             pr::PROTOCOL_VERSION + 1);  // the next version
  r.core.poll();
  r.drain();
  auto n = r.take<pr::Nack>();
  CHECK_EQ(n.size(), 4);
  if (n.size() == 4) {
    CHECK(n[0].code == pr::NackCode::BAD_LENGTH);
    CHECK_EQ(n[0].re_seq, 40);
    CHECK(n[1].code == pr::NackCode::UNKNOWN_TYPE);
    CHECK(n[2].code == pr::NackCode::UNKNOWN_TYPE);
    CHECK(n[3].code == pr::NackCode::BAD_VERSION);
  }
  // A frame with a bad CRC gets no reply and is counted.
  uint8_t buf[pr::MAX_WIRE_BYTES];
  pr::Header h;
  h.type = static_cast<uint8_t>(pr::MsgType::GET_STATUS);
  const size_t len = pr::encode_frame(h, nullptr, 0, buf, sizeof buf);
  buf[2] ^= 0x10;
  r.board.rx.insert(r.board.rx.end(), buf, buf + len);
  r.core.poll();
  r.drain();
  CHECK(r.inbox.empty());
  CHECK_EQ(r.core.rx_counters().crc_errors, 1);
}

TEST(set_config_is_busy_while_moving_and_all_or_nothing) {
  Rig r;
  short_blend(r);
  Config c = r.core.default_config();
  c.blend_s = 0.1f;
  pr::SetConfig bad = config_to_set_config(c);
  bad.kp_counts_per_rad = 100.0f;
  bad.tracking_limit_rad = -1.0f;  // field 9
  const Received rep = r.request(bad);
  CHECK_EQ(nack_code(rep), nack::BAD_VALUE);
  CHECK_EQ(as<pr::Nack>(rep).detail_index, 9);
  CHECK(r.ctl().config().kp_counts_per_rad > 800.0f);  // nothing applied
  pr::SetConfig nan = config_to_set_config(c);
  nan.d_cutoff_hz = NAN;
  CHECK_EQ(as<pr::Nack>(r.request(nan)).detail_index, 3);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(10);
  CHECK_EQ(nack_code(r.request(config_to_set_config(c))), nack::BUSY);
  CHECK_EQ(nack_code(r.request(pr::Start{})), nack::BUSY);
  const pr::Config got = as<pr::Config>(r.request(pr::GetConfig{}));
  CHECK(got.blend_s == 0.1f);
}

TEST(a_new_config_restarts_the_pidf_so_no_integral_of_the_old_gains_remains) {
  Rig r;
  r.board.follow = false;
  r.board.q1_q16 = 3277;  // 0.05 rad off the rest reference: the integral winds up
  r.run(2000);
  CHECK(r.board.u_q8 != 0);
  Config c = r.core.default_config();
  c.kp_counts_per_rad = 0.0f;
  c.ki_counts_per_rad_s = 0.0f;
  c.kd_counts_s_per_rad = 0.0f;
  c.gravity_gain_counts = 0.0f;
  CHECK(is_ack(r.request(config_to_set_config(c))));
  r.run(10);
  CHECK_EQ(r.board.u_q8, 0);
}

TEST(an_invalid_trajectory_is_refused_with_its_rule_and_never_queued) {
  Rig r;
  pr::LoadTrajectory m = traj(1);
  m.q1_coeffs_rad[3] = 3.0f;  // with a0 0.1 and a1 0.3: peak > pi
  const Received rep = r.request(m);
  CHECK_EQ(nack_code(rep), nack::Q1_LIMIT);
  CHECK(as<pr::Nack>(rep).detail_value > 3.14159f);
  m = traj(1);
  m.frequency_hz = 6.0f;
  CHECK_EQ(nack_code(r.request(m)), nack::FREQ_RANGE);
  m = traj(1);
  m.q2_coeffs_rad[5] = INFINITY;
  const Received r2 = r.request(m);
  CHECK_EQ(nack_code(r2), nack::NOT_FINITE);
  CHECK_EQ(as<pr::Nack>(r2).detail_index, 17 + 5);
  CHECK_EQ(r.ctl().queued(), 0);
  CHECK_EQ(nack_code(r.request(pr::Start{})), nack::NOTHING_LOADED);
}

TEST(a_board_answering_more_than_it_was_given_loses_and_moves_nothing) {
  Rig r;
  r.board.answer_minus_one = true;
  r.send(pr::GetInfo{});
  r.send(pr::Ping{});
  for (int i = 0; i < 20; ++i) r.core.poll();
  CHECK(r.board.tx.empty());
  r.board.answer_minus_one = false;
  r.core.poll();
  r.drain();
  CHECK_EQ(r.take<pr::Hello>().size(), 1);
  CHECK_EQ(r.take<pr::Pong>().size(), 1);
}

TEST(hello_on_boot_and_on_get_info_and_ping_pong) {
  Rig r;
  r.core.boot();
  r.core.poll();
  r.drain();
  auto h = r.take<pr::Hello>();
  CHECK_EQ(h.size(), 1);
  if (!h.empty()) {
    CHECK_EQ(h[0].re_seq, 0xFFFF);
    CHECK_EQ(h[0].schema_hash, pr::SCHEMA_HASH);
    CHECK_EQ(h[0].harmonics_per_axis, 8);
    CHECK_EQ(h[0].queue_capacity, 2);
  }
  const pr::Hello h2 = as<pr::Hello>(r.request(pr::GetInfo{}));
  CHECK(h2.loop_rate_hz == 6500.0f);
  pr::Ping p;
  p.token = 0xABCD1234u;
  r.run(6500);
  const pr::Pong pong = as<pr::Pong>(r.request(p));
  CHECK_EQ(pong.token, 0xABCD1234u);
  CHECK(pong.uptime_ms >= 999 && pong.uptime_ms <= 1001);
}

TEST(the_fake_board_and_the_sil_board_pass_the_board_conformance_checks) {
  auto check = [](bool ok, const char* what) {
    if (!ok) {
      ++g_failures_in_test;
      fprintf(stderr, "  CHECK failed: %s\n", what);
    }
  };
  FakeBoard fake;
  const flaplab_test::ConformanceProbe fake_probe{
      [](void* c) { return abs_i32(static_cast<FakeBoard*>(c)->u_q8); }, &fake, nullptr, 0};
  flaplab_test::check_board_conforms(fake, fake_probe, check);
  CHECK(fake.calibrator() == nullptr);
  flaplab_sil::SilBoard sil;
  // the SIL keeps a table like a board (export/import), but runs no calibration
  flaplab::CalibTable t;
  t.steps_per_rev = flaplab_sil::kStepsPerRev;
  t.direction = -1;
  for (uint16_t i = 0; i < t.steps_per_rev; ++i)
    t.points[i] = static_cast<uint16_t>(60000u - (static_cast<uint32_t>(i) * 65536u) / 200u);
  uint8_t blob[flaplab::calib_blob_bytes(flaplab::kCalibMaxSteps)];
  const uint16_t n = static_cast<uint16_t>(flaplab::calib_write_blob(t, blob, sizeof blob));
  const flaplab_test::ConformanceProbe sil_probe{
      [](void* c) { return abs_i32(static_cast<flaplab_sil::SilBoard*>(c)->u_q8_); }, &sil, blob,
      n};
  CHECK(sil.calibrator() != nullptr && sil.calibrator()->calibration_valid());
  CHECK(!sil.calibrator()->calib_run_supported());
  flaplab_test::check_board_conforms(sil, sil_probe, check);
}

TEST(calibration_commands_are_unsupported_on_a_board_without_it) {
  Rig r;
  CHECK_EQ(nack_code(r.request(pr::CalibRun{})), nack::UNSUPPORTED);
  CHECK_EQ(nack_code(r.request(pr::CalibRead{})), nack::UNSUPPORTED);
}

// =============================================================================================
// Calibration table

namespace {
CalibTable ideal_table(int8_t dir, uint16_t origin) {
  CalibTable t;
  t.steps_per_rev = 200;
  t.direction = dir;
  for (int i = 0; i < 200; ++i)
    t.points[i] = static_cast<uint16_t>(origin + dir * (i * 65536 / 200));
  return t;
}
}  // namespace

TEST(a_calibration_blob_round_trips_and_each_rule_is_reported) {
  uint8_t blob[calib_blob_bytes(200)];
  const size_t n = calib_write_blob(ideal_table(1, 777), blob, sizeof blob);
  CHECK_EQ(n, 416);
  CalibTable t;
  CHECK_EQ(calib_parse_blob(blob, n, 200, &t), -1);
  CHECK_EQ(t.points[5], static_cast<uint16_t>(777 + 5 * 65536 / 200));
  struct Case {
    size_t offset;
    uint8_t value;
    int rule;
  };
  const Case cases[] = {{0, 0x00, 0}, {4, 2, 1}, {6, 0x90, 2}, {8, 0, 3}, {20, 0x55, 4}};
  for (const Case& c : cases) {
    uint8_t b[sizeof blob];
    memcpy(b, blob, n);
    b[c.offset] = c.value;
    CHECK_EQ(calib_parse_blob(b, n, 200, &t), c.rule);
  }
  CHECK_EQ(calib_parse_blob(blob, n, 400, &t), 2);  // not this motor's steps per turn
  CalibTable bad = ideal_table(1, 0);
  bad.points[10] = static_cast<uint16_t>(bad.points[10] + 200);  // one step 61 % too long
  const size_t m = calib_write_blob(bad, blob, sizeof blob);
  CHECK_EQ(calib_parse_blob(blob, m, 200, &t), 5);
}

TEST(the_lookup_maps_each_full_step_to_its_rotor_angle_in_both_directions) {
  for (int8_t dir : {int8_t{1}, int8_t{-1}}) {
    CalibTable t = ideal_table(dir, 40000);
    t.points[7] = static_cast<uint16_t>(t.points[7] + dir * 40);  // a non-linear encoder
    CalibLookup l;
    l.build(t);
    for (int i = 0; i < 200; i += 7) {
      const int32_t want = i * 65536 / 200;
      const int32_t got = l.rotor_u16(t.points[i]);
      // 64-count grid, interpolated: a few counts at a kink of the table (8 counts = 0.8 mrad).
      CHECK(abs(static_cast<int16_t>(static_cast<uint16_t>(got - want))) <= (i == 7 ? 8 : 2));
    }
  }
}

TEST(a_calibration_run_measures_every_step_or_reports_a_wrong_direction) {
  // A motor that lands exactly on the commanded full step; encoder reversed and offset.
  CalibrationRun run;
  CalibrationRun::Params p;
  p.settle_ticks = 3;
  p.samples = 2;
  run.begin(p);
  CalibCommand cmd{0, 0};
  uint16_t enc = 5000;
  int ticks = 0;
  int32_t rotor_step = 0;
  uint32_t last_e = 0;
  while (!run.tick(enc, true, &cmd) && ticks < 100000) {
    // The rotor follows the commanded full step (+-1 step per change of the electrical angle).
    rotor_step += static_cast<int32_t>(cmd.electrical_bam - last_e) / 0x40000000;
    last_e = cmd.electrical_bam;
    enc = static_cast<uint16_t>(5000 - rotor_step * 65536 / 200);
    ++ticks;
  }
  CHECK(run.measured());  // the tick only measures; the table is checked in loop context
  CHECK_EQ(run.finish(), calib_result::OK);
  CHECK(!run.measured());
  CHECK_EQ(run.result(), calib_result::OK);
  CHECK_EQ(run.table().direction, -1);
  CHECK(run.worst_step_error_rad() < 0.001f);
  // An encoder that does not move: DIRECTION.
  run.begin(p);
  ticks = 0;
  while (!run.tick(1234, true, &cmd) && ticks < 100000) ++ticks;
  CHECK(!run.measured());
  CHECK_EQ(run.result(), calib_result::DIRECTION);
  CHECK_EQ(run.finish(), calib_result::DIRECTION);
  CHECK_EQ(cmd.current_q8, 0);
}

// ---- RUNAWAY's velocity criterion --------------------------------------------------------------

int32_t q16_per_tick(double rad_s) {
  return static_cast<int32_t>(rad_s / 6500.0 * 65536.0);
}

TEST(q1_moving_faster_than_the_runaway_velocity_at_rest_is_cut_within_two_windows) {
  Rig r;
  r.board.follow = false;
  r.board.drift_q16 = q16_per_tick(25.0);  // default limit 20 rad/s
  const uint32_t window = static_cast<uint32_t>(kRunawayVelocityWindowS * 6500.0f + 0.5f);
  uint32_t ticks = 0;
  while (!(r.ctl().faults() & fault::RUNAWAY) && ticks < 10 * window) {
    r.run(1);
    ++ticks;
  }
  CHECK(r.ctl().faults() & fault::RUNAWAY);
  CHECK(ticks <= 2 * window + 2);
  CHECK_EQ(r.board.u_q8, 0);
}

TEST(q1_moving_just_under_the_runaway_velocity_at_rest_is_no_runaway) {
  Rig r;
  r.board.follow = false;
  r.board.drift_q16 = q16_per_tick(18.0);
  r.run(650);  // 0.1 s: 1.8 rad, inside the position limit
  CHECK_EQ(r.ctl().faults() & fault::RUNAWAY, 0);
}

TEST(the_runaway_velocity_is_a_config_field_and_applies_only_where_the_reference_is_rest) {
  Rig r;
  Config c = r.core.default_config();
  c.blend_s = 0.1f;
  c.runaway_velocity_rad_s = 5.0f;  // below the episode's ~9 rad/s
  CHECK(is_ack(r.request(config_to_set_config(c))));
  CHECK(is_ack(r.request(traj(1))));  // 5 Hz, a1 = 0.3 rad: up to 9.4 rad/s, followed
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(2500);
  CHECK(is_ack(r.request(pr::Stop{})));
  r.run(2000);  // the stop's blend (from the running trajectory), then IDLE at rest
  CHECK_EQ(r.ctl().faults(), 0);
  CHECK_EQ(r.ctl().state(), state::IDLE);
  r.board.follow = false;
  r.board.drift_q16 = q16_per_tick(6.0);
  r.run(300);
  CHECK(r.ctl().faults() & fault::RUNAWAY);
  c.runaway_velocity_rad_s = 0.0f;  // out of its range (0, 1000]
  CHECK_EQ(nack_code(r.request(config_to_set_config(c))), nack::BAD_VALUE);
}

// ---- the open-loop step (OPEN_LOOP_STEP, STEPPING) and DIAG -------------------------------------

pr::OpenLoopStep step_cmd(float effort, uint16_t ms) {
  pr::OpenLoopStep m;
  m.effort_counts = effort;
  m.duration_ms = ms;
  return m;
}

TEST(an_open_loop_step_drives_its_effort_for_its_duration_then_holds_rest_again) {
  Rig r;
  r.board.follow = false;
  r.board.plant_gain = 1;
  CHECK(is_ack(r.request(step_cmd(10.0f, 20))));  // 130 ticks
  CHECK_EQ(r.ctl().state(), state::STEPPING);
  r.run(130, false);
  for (size_t i = 0; i < 130; ++i) CHECK_EQ(r.u_log[i], 10 * 256);
  CHECK_EQ(r.ctl().state(), state::IDLE);
  const int32_t moved = r.board.q1_q16;
  CHECK(moved > 0);
  auto d = as<pr::Diag>(r.request(pr::GetDiag{}));
  CHECK_EQ(d.step_ticks, 130);
  CHECK(d.step_status == pr::ResultStatus::COMPLETE);
  CHECK(d.step_q1_end_rad > d.step_q1_start_rad);
  CHECK(d.step_q1_start_rad < 0.001f);
  r.run(1, false);
  CHECK(r.u_log.back() < 0);  // the loop holds rest again: it pushes q1 back
  CHECK_EQ(d.flags, 0);       // the fake board has no clock and no encoder diagnostics
}

TEST(an_open_loop_step_is_bounded_and_refused_outside_idle_or_with_a_fault) {
  Rig r;
  const struct {
    float effort;
    uint16_t ms;
    uint8_t nack;
    int16_t index;
  } cases[] = {
      {30.5f, 100, nack::BAD_VALUE, 0},  // above OPEN_LOOP_EFFORT_MAX_COUNTS
      {-31.0f, 100, nack::BAD_VALUE, 0}, {10.0f, 0, nack::BAD_VALUE, 1},  // no duration
      {10.0f, 501, nack::BAD_VALUE, 1},  // above OPEN_LOOP_DURATION_MAX_MS
      {NAN, 100, nack::NOT_FINITE, 0},
  };
  for (const auto& c : cases) {
    const Received rep = r.request(step_cmd(c.effort, c.ms));
    CHECK_EQ(nack_code(rep), c.nack);
    if (nack_code(rep)) CHECK_EQ(as<pr::Nack>(rep).detail_index, c.index);
    CHECK_EQ(r.ctl().state(), state::IDLE);
  }
  Config cfg = r.core.default_config();
  cfg.effort_limit_counts = 8.0f;  // the config's effort limit bounds it too
  cfg.integral_limit_counts = 8.0f;
  CHECK(is_ack(r.request(config_to_set_config(cfg))));
  CHECK_EQ(nack_code(r.request(step_cmd(9.0f, 100))), nack::BAD_VALUE);
  CHECK(is_ack(r.request(step_cmd(-8.0f, 500))));
  CHECK_EQ(nack_code(r.request(step_cmd(1.0f, 10))), nack::BUSY);  // already stepping
  CHECK_EQ(nack_code(r.request(pr::Start{})), nack::BUSY);
  CHECK_EQ(nack_code(r.request(config_to_set_config(cfg))), nack::BUSY);
  CHECK(is_ack(r.request(pr::Stop{})));  // STOP ends it
  CHECK_EQ(r.ctl().state(), state::IDLE);
  CHECK(as<pr::Diag>(r.request(pr::GetDiag{})).step_status == pr::ResultStatus::ABORTED);
  short_blend(r);
  CHECK(is_ack(r.request(traj(1))));
  CHECK(is_ack(r.request(pr::Start{})));
  r.run(10);
  CHECK_EQ(nack_code(r.request(step_cmd(5.0f, 100))), nack::BUSY);  // in an episode
  CHECK(is_ack(r.request(pr::Estop{})));
  CHECK_EQ(nack_code(r.request(step_cmd(5.0f, 100))), nack::FAULT_ACTIVE);
}

TEST(any_fault_during_an_open_loop_step_cuts_its_effort_at_once) {
  // A level-1 fault (the position limit), ESTOP, a bad encoder frame, the velocity criterion.
  for (int kind = 0; kind < 4; ++kind) {
    Rig r;
    r.board.follow = false;
    Config c = r.core.default_config();
    if (kind == 0) c.q1_limit_rad = 0.05f;
    CHECK(is_ack(r.request(config_to_set_config(c))));
    CHECK(is_ack(r.request(step_cmd(20.0f, 500))));
    r.run(10, false);
    CHECK_EQ(r.u_log.back(), 20 * 256);
    if (kind == 0) r.board.q1_q16 = static_cast<int32_t>(0.06 * 65536);
    if (kind == 1) CHECK(is_ack(r.request(pr::Estop{})));
    if (kind == 2) r.board.encoder_ok = false;
    if (kind == 3) r.board.drift_q16 = q16_per_tick(30.0);
    r.run(kind == 3 ? 160 : 2, false);
    CHECK_EQ(r.u_log.back(), 0);
    if (kind == 2) {
      CHECK_EQ(r.ctl().state(), state::STEPPING);  // one bad frame: no effort that tick only
      r.run(3, false);
    }
    CHECK_EQ(r.ctl().state(), state::FAULT);
    const auto d = as<pr::Diag>(r.request(pr::GetDiag{}));
    CHECK(d.step_status == (kind == 1 ? pr::ResultStatus::ABORTED : pr::ResultStatus::FAULTED));
    const uint32_t expect[] = {fault::POSITION_LIMIT, fault::ESTOP, fault::ENCODER, fault::RUNAWAY};
    CHECK(r.ctl().faults() & expect[kind]);
    r.run(100, false);
    CHECK_EQ(r.u_log.back(), 0);  // and stays cut
  }
}

TEST(diag_reads_the_tick_count_with_the_boards_clock_and_its_encoder_diagnostics) {
  Rig r;
  r.board.has_clock = true;
  r.board.has_diag = true;
  r.board.clock = 123456789u;
  r.board.diag = 0x0180;  // LF, AGC 128
  r.run(77);
  const auto d = as<pr::Diag>(r.request(pr::GetDiag{}));
  CHECK_EQ(d.flags, 3);
  CHECK_EQ(d.tick_count, 77);
  CHECK_EQ(d.clock_us, 123456789u);
  CHECK_EQ(d.encoder_diag, 0x0180);
  CHECK_EQ(d.step_ticks, 0);
}

TEST(the_sil_board_reads_its_measurement_rounded_as_lround_rounds) {
  // round_half_away replaces the libm lround of every SIL tick; the same value for any clamped
  // measurement: halves, their neighbours, negatives, the clamp bounds, and a sweep
  const double edges[] = {0.0,
                          -0.0,
                          0.5,
                          -0.5,
                          1.5,
                          -1.5,
                          2.5,
                          -2.5,
                          0.49999999999999994,
                          -0.49999999999999994,
                          2.0e9,
                          -2.0e9,
                          1999999999.5,
                          -1999999999.5,
                          123456.5,
                          -123456.5};
  for (double v : edges) CHECK_EQ(flaplab_sil::round_half_away(v), lround(v));
  uint64_t x = 88172645463325252ull;  // xorshift64: values of every magnitude up to the clamp
  int differ = 0;
  for (int i = 0; i < 200000; ++i) {
    x ^= x << 13;
    x ^= x >> 7;
    x ^= x << 17;
    double v = (static_cast<double>(x >> 11) / 9007199254740992.0 - 0.5) * 4.0e9;
    if (i % 3 == 1) v = floor(v / 65536.0) + 0.5;  // q16 halves near zero
    if (i % 3 == 2) v = nextafter(floor(v) + 0.5, (i & 4) ? 3.0e9 : -3.0e9);
    if (flaplab_sil::round_half_away(v) != lround(v)) ++differ;
  }
  CHECK_EQ(differ, 0);
  flaplab_sil::SilBoard b;
  int32_t q = 0;
  b.q1_meas_rad = -1.2345678901 / 65536.0 * 3.5;
  CHECK(b.read_q1(&q));
  CHECK_EQ(q, lround(b.q1_meas_rad * 65536.0));
  b.q1_meas_rad = 1.0e12;  // beyond the clamp
  CHECK(b.read_q1(&q));
  CHECK_EQ(q, 2000000000);
}

int main() {
  int passed = 0, failed = 0;
  for (const TestCase& t : registry()) {
    g_failures_in_test = 0;
    t.fn();
    if (g_failures_in_test) {
      ++failed;
      fprintf(stderr, "FAIL %s\n", t.name);
    } else {
      ++passed;
    }
  }
  printf("firmware core: %d passed, %d failed\n", passed, failed);
  return failed ? 1 : 0;
}
