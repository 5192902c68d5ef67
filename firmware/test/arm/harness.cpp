// Cortex-M0+ link harness of the core: a fake board and a main that boots the core, loads and
// starts one episode (7 harmonics on both axes) through the real protocol path, and ticks. It
// proves the core links for the target without heap or double routines (firmware.mk checks the
// symbols), gives flash/RAM figures, and is what bench/tick.py emulates: the bench calls
// `bench_setup` once and then `bench_tick` per tick, reading `bench_u_q8` etc.
#include <math.h>
#include <string.h>

#include "core.h"

using namespace flaplab;

namespace {

class HarnessBoard final : public Board {
 public:
  bool read_q1(int32_t* q1_q16) override {
    *q1_q16 = q1_q16_;
    return true;
  }
  void write_q1_effort(int32_t u_q8) override { u_q8_ = u_q8; }
  void write_q2_angle(int32_t q2_q16) override { q2_q16_ = q2_q16; }
  size_t serial_read(uint8_t* buf, size_t cap) override {
    const size_t n = rx_len_ - rx_pos_ < cap ? rx_len_ - rx_pos_ : cap;
    memcpy(buf, rx_ + rx_pos_, n);
    rx_pos_ += n;
    return n;
  }
  size_t serial_write(const uint8_t* buf, size_t n) override {
    (void)buf;
    return n;  // the host reads everything
  }
  void push_rx(const uint8_t* p, size_t n) {
    memcpy(rx_ + rx_len_, p, n);
    rx_len_ += n;
  }

  int32_t q1_q16_ = 0;
  int32_t u_q8_ = 0;
  int32_t q2_q16_ = 0;

 private:
  uint8_t rx_[512];
  size_t rx_len_ = 0;
  size_t rx_pos_ = 0;
};

HarnessBoard g_board;
const DeviceInfo kInfo = {0, {6500.0f, 3.14159265f, 1.57079633f, 200.0f}, 40.0f};
Core g_core(g_board, kInfo);

template <class M>
void send(const M& m, uint16_t seq) {
  uint8_t buf[protocol::MAX_WIRE_BYTES];
  const size_t n = protocol::encode_message(m, seq, buf, sizeof buf);
  g_board.push_rx(buf, n);
}

}  // namespace

extern "C" {
volatile int32_t bench_u_q8;
volatile uint32_t bench_state;
volatile int32_t bench_q1_q16;

// Boot, load an episode at `freq_hz` with 7 harmonics on both axes, start it, and tick until it
// records (plant: the measurement follows the reference with a small lag).
__attribute__((noinline, used)) void bench_setup(float freq_hz) {
  g_core.boot();
  // The harness sends no keepalive: the longest watchdog, so the episode runs to its end.
  const Config d = g_core.default_config();
  protocol::SetConfig c = config_to_set_config(d);
  c.watchdog_ms = 10000;  // the longest allowed: 65,000 ticks, longer than the episode
  send(c, 100);
  protocol::LoadTrajectory m;
  m.episode_id = 1;
  m.frequency_hz = freq_hz;
  m.unrecorded_half_periods = 1;
  m.recorded_periods = 1;
  for (int n = 1; n <= 7; ++n) {
    m.q1_coeffs_rad[2 * n - 1] = 0.2f / static_cast<float>(n);
    m.q1_coeffs_rad[2 * n] = -0.1f / static_cast<float>(n);
    m.q2_coeffs_rad[2 * n - 1] = 0.1f / static_cast<float>(n);
    m.q2_coeffs_rad[2 * n] = 0.12f / static_cast<float>(n);
  }
  m.q1_coeffs_rad[0] = 0.1f;
  send(m, 0);
  send(protocol::Start(), 1);
  g_core.poll();
}

__attribute__((noinline, used)) void bench_tick() {
  g_core.tick();
  bench_u_q8 = g_board.u_q8_;
  bench_state = g_core.controller().state();
  // The "plant": the measurement moves a quarter of the way to the reference each tick.
  const int32_t ref = g_core.controller().last().q1_ref_q16;
  g_board.q1_q16_ += (ref - g_board.q1_q16_) >> 2;
  bench_q1_q16 = g_board.q1_q16_;
}

__attribute__((noinline, used)) void bench_poll() {
  g_core.poll();
}
}

int main() {
  bench_setup(1.0f);
  for (;;) {
    bench_tick();
    bench_poll();
  }
}
