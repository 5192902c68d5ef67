// The Mechaduino board layer (firmware/src/) built on the PC against the Arduino API stub, and
// driven through setup()/loop()/TC5_Handler(): USB pumped in <= 64-byte writes without blocking,
// encoder frames checked, NO_CALIBRATION until a table is imported, a valid import stored and
// used. Prints "N passed, M failed".
#include <stdio.h>
#include <string.h>

#include <math.h>

#include "board_conformance.h"
#include "calibration.h"
#include "flash_store.h"
#include "mechaduino_board.h"
#include "pins.h"
#include "protocol_enums.h"
#include "protocol/protocol.h"
#include "servo_pwm.h"
#include "stub.h"

extern "C" void TC5_Handler();
extern "C" void TC3_Handler();

namespace pr = flaplab::protocol;

namespace {
int g_passed = 0, g_failed = 0;
void check(bool ok, const char* what) {
  if (ok) {
    ++g_passed;
  } else {
    ++g_failed;
    fprintf(stderr, "FAIL %s\n", what);
  }
}

uint16_t g_seq = 0;
template <class M>
void host_send(const M& m) {
  uint8_t buf[pr::MAX_WIRE_BYTES];
  const size_t n = pr::encode_message(m, g_seq++, buf, sizeof buf);
  g_stub.rx.insert(g_stub.rx.end(), buf, buf + n);
}

std::vector<std::pair<uint8_t, std::vector<uint8_t>>> host_receive() {
  std::vector<std::pair<uint8_t, std::vector<uint8_t>>> out;
  static pr::FrameDecoder dec;
  for (uint8_t b : g_stub.tx) {
    if (dec.push(b) == pr::DecodeStatus::FRAME_READY) {
      const pr::FrameView& f = dec.frame();
      out.push_back({f.header.type, std::vector<uint8_t>(f.payload, f.payload + f.payload_len)});
    }
  }
  g_stub.tx.clear();
  return out;
}

void run(int loops, int ticks_per_loop = 10) {
  for (int i = 0; i < loops; ++i) {
    for (int t = 0; t < ticks_per_loop; ++t) TC5_Handler();
    loop();
    ++g_stub.millis;
  }
}

template <class M>
bool find(const std::vector<std::pair<uint8_t, std::vector<uint8_t>>>& msgs, M* out) {
  for (const auto& m : msgs) {
    if (m.first == static_cast<uint8_t>(M::TYPE))
      return pr::unpack(m.second.data(), m.second.size(), *out);
  }
  return false;
}
}  // namespace

int main() {
  setup();
  check(g_stub.irq_enabled, "setup starts the loop timer interrupt");
  check(g_stub.spi_mode == SPI_MODE1 && g_stub.spi_clock <= 8000000,
        "encoder SPI is mode 1 at <= 8 MHz");
  check(TC3->COUNT16.CC[0].reg == 4500 &&
            (TC3->COUNT16.CTRLA.reg &
             (TC_CTRLA_WAVEGEN_NPWM | TC_CTRLA_PRESCALER_DIV16 | TC_CTRLA_ENABLE)) ==
                (TC_CTRLA_WAVEGEN_NPWM | TC_CTRLA_PRESCALER_DIV16 | TC_CTRLA_ENABLE),
        "servo: TC3 single-slope PWM at 3 MHz, 1500 us (the centre) at boot");
  check(
      (PORT->Group[0].PINCFG[18].reg & PORT_PINCFG_PMUXEN) && PORT->Group[0].PMUX[9].bit.PMUXE == 4,
      "servo: D10 = PA18 handed to TC3/WO[0] (function E)");
  check(g_stub.irq_priority[TC5_IRQn] == 0 && g_stub.irq_priority[USB_IRQn] > 0 &&
            g_stub.irq_priority[TC3_IRQn] > 0 && (g_stub.irq_enabled_mask & (1u << TC3_IRQn)),
        "the control interrupt alone at priority 0, USB and the servo frame below it");

  // Boot HELLO goes out in packets of at most 64 bytes, only as the endpoint has room.
  g_stub.usb_room = 0;
  run(5);
  check(g_stub.tx.empty(), "nothing is written while the USB endpoint is full");
  g_stub.usb_room = 20;
  run(10);
  bool small = true;
  for (size_t w : g_stub.writes) small = small && w <= 20;
  check(small && !g_stub.writes.empty(), "writes never exceed availableForWrite()");
  g_stub.usb_room = 64;
  run(5);
  auto msgs = host_receive();
  pr::Hello hello;
  check(find(msgs, &hello), "HELLO after boot");
  check(hello.device_kind == pr::DeviceKind::BOARD && (hello.flags & 1) == 0,
        "HELLO: a board, calibration not valid");
  check(hello.loop_rate_hz > 6499.0f && hello.loop_rate_hz < 6500.0f, "HELLO: the true timer rate");
  pr::Fault fault;
  check(find(msgs, &fault) && (fault.faults & flaplab::fault::NO_CALIBRATION),
        "NO_CALIBRATION latched");

  // Without a table START is refused.
  host_send(pr::LoadTrajectory{});
  host_send(pr::Start{});
  run(5);
  msgs = host_receive();
  pr::Nack nack;
  check(find(msgs, &nack) && nack.code == pr::NackCode::FAULT_ACTIVE,
        "no table: LOAD/START refused");

  // Encoder frames: bad parity and the error flag are counted, the last good angle kept.
  g_stub.encoder_angle14 = 1000;
  run(1);
  g_stub.encoder_bad_parity = true;
  run(1, 1);
  g_stub.encoder_bad_parity = false;
  g_stub.encoder_error_flag = true;
  run(1, 1);
  g_stub.encoder_error_flag = false;
  run(1);
  host_send(pr::GetStatus{});
  run(3);
  msgs = host_receive();
  pr::Status st;
  check(find(msgs, &st) && st.encoder_errors == 2, "two bad encoder frames counted");
  check(g_stub.spi_last_command == 0xFFFF, "every read leaves ANGLECOM asked for the next one");

  // The magnet too weak (MAGL), too strong (MAGH) or a CORDIC overflow: the read is bad; three
  // in a row latch ENCODER (the core's filter) and cut the coils.
  {
    mechaduino::MechaduinoBoard b;
    g_stub.encoder_angle14 = 321;
    b.begin();
    uint16_t a = 0;
    mechaduino::As5047 enc;
    enc.begin();
    check(enc.read(&a) && a == 321 * 4, "a read with a good magnet: the angle");
    bool all_bad = true;
    for (uint16_t bit : {uint16_t{1u << 11}, uint16_t{1u << 10}, uint16_t{1u << 9}}) {
      g_stub.encoder_diag = static_cast<uint16_t>(0x0180u | bit);
      g_stub.encoder_angle14 = 999;
      all_bad = all_bad && !enc.read(&a) && a == 321 * 4;
    }
    g_stub.encoder_diag = 0x0180;
    check(all_bad, "MAGL, MAGH or COF in DIAAGC: a bad read, the last good angle kept");
    check(enc.read(&a) && a == 999 * 4, "a good magnet again: good reads");
    g_stub.encoder_angle14 = 0;  // back at the hanging rest (the boot reading)
  }

  // Import an ideal table: stored, used, NO_CALIBRATION cleared.
  flaplab::CalibTable t;
  t.steps_per_rev = 200;
  t.direction = 1;
  for (int i = 0; i < 200; ++i) t.points[i] = static_cast<uint16_t>(1234 + i * 65536 / 200);
  uint8_t blob[flaplab::calib_blob_bytes(200)];
  const size_t n = flaplab::calib_write_blob(t, blob, sizeof blob);
  const uint16_t chunks = static_cast<uint16_t>((n + 31) / 32);
  for (uint16_t c = 0; c < chunks; ++c) {
    pr::CalibWrite w;
    w.chunk = c;
    w.chunks = chunks;
    w.data_len = static_cast<uint8_t>(n - c * 32u < 32u ? n - c * 32u : 32u);
    memcpy(w.data, blob + c * 32u, w.data_len);
    host_send(w);
    run(3);
  }
  msgs = host_receive();
  int acks = 0;
  for (const auto& m : msgs) acks += m.first == static_cast<uint8_t>(pr::MsgType::ACK);
  check(acks == chunks, "every calibration chunk ACKed");
  pr::ClearFaults cf;
  cf.mask = 0xFFFFFFFFu;
  host_send(cf);
  host_send(pr::GetInfo{});
  host_send(pr::GetStatus{});
  run(5);
  msgs = host_receive();
  check(find(msgs, &hello) && (hello.flags & 1) == 1, "HELLO flags: calibration valid");
  check(find(msgs, &st) && st.faults == 0 && st.state == pr::State::IDLE, "no fault left, IDLE");
  pr::CalibRead rd;
  rd.chunk = 1;
  host_send(rd);
  run(3);
  msgs = host_receive();
  pr::CalibData cd;
  check(find(msgs, &cd) && cd.chunks == chunks && cd.data_len == 32 &&
            memcmp(cd.data, blob + 32, 32) == 0,
        "CALIB_READ exports the stored blob");

  // Import errors: a chunk out of order, then a table with a bad CRC (rule 4).
  {
    pr::CalibWrite w;
    w.chunk = 3;
    w.chunks = chunks;
    w.data_len = 32;
    host_send(w);
    run(3);
    msgs = host_receive();
    check(find(msgs, &nack) && nack.code == pr::NackCode::CALIB_SEQUENCE,
          "a chunk out of order: CALIB_SEQUENCE");
    uint8_t bad[sizeof blob];
    memcpy(bad, blob, n);
    bad[100] ^= 0x01;
    for (uint16_t c = 0; c < chunks; ++c) {
      w.chunk = c;
      w.data_len = static_cast<uint8_t>(n - c * 32u < 32u ? n - c * 32u : 32u);
      memcpy(w.data, bad + c * 32u, w.data_len);
      host_send(w);
      run(3);
    }
    msgs = host_receive();
    check(find(msgs, &nack) && nack.code == pr::NackCode::CALIB_INVALID && nack.detail_index == 4,
          "a corrupted table: CALIB_INVALID, rule 4 (crc)");
  }

  // A calibration run with an encoder that never moves ends with DIRECTION, motor off. The
  // shaft hangs at the rest (the boot reading), so the controller holding q1 = 0 after the run
  // has nothing to correct.
  g_stub.encoder_angle14 = 0;
  host_send(pr::CalibRun{});
  run(3);
  host_send(pr::GetStatus{});
  run(3);
  msgs = host_receive();
  check(find(msgs, &st) && st.state == pr::State::CALIBRATING, "CALIB_RUN: CALIBRATING");
  run(100, 10);
  msgs = host_receive();
  pr::CalibDone done;
  check(find(msgs, &done) && done.result == pr::CalibResult::DIRECTION, "CALIB_DONE: DIRECTION");
  check(TCC0->CCB[0].reg == 0 && TCC1->CCB[1].reg == 0, "coils off after the run");
  host_send(pr::GetStatus{});
  run(3);
  msgs = host_receive();
  check(find(msgs, &st) && st.state == pr::State::IDLE,
        "back to IDLE, the stored table still used");

  // q2: the command reaches the timer at a frame's start, never mid-frame past an edge.
  {
    pr::Start start;  // IDLE: the q2 command stays 0 -> 1500 us
    (void)start;
    mechaduino::servo_pwm_set(6000);  // 2000 us, as loop() would post it
    TC3->COUNT16.COUNT.reg = 2000;    // the interrupt came late: the count is past 500 us
    TC3_Handler();
    check(TC3->COUNT16.CC[0].reg == 4500,
          "servo: a late frame interrupt leaves this frame's width");
    TC3->COUNT16.COUNT.reg = 30;  // at the frame's start
    TC3_Handler();
    check(TC3->COUNT16.CC[0].reg == 6000, "servo: the new width is written at the frame's start");
    mechaduino::servo_pwm_set(100);
    TC3_Handler();
    check(TC3->COUNT16.CC[0].reg == mechaduino::kServoMinCounts,
          "servo: the width is clamped to 500 us");
    run(2);  // loop() posts the IDLE command (q2 = 0) again
    TC3_Handler();
    check(TC3->COUNT16.CC[0].reg == 4500, "servo: loop() posts q2 = 0 as 1500 us");
  }

  // A USB stack that refuses every write ((size_t)-1: not configured / host stopped reading):
  // loop() keeps running, nothing is lost, the link works again when the host comes back.
  {
    host_receive();
    g_stub.usb_refuses = true;
    host_send(pr::GetInfo{});
    run(50);
    check(g_stub.tx.empty(), "a refused write hands nothing to the host");
    g_stub.usb_refuses = false;
    run(20);
    auto back = host_receive();
    check(find(back, &hello) && hello.loop_rate_hz > 6499.0f,
          "after the refusals the reply arrives whole");
  }

  // q1 unwrap: exact (the u16 count times 2 pi / 2^16, floored) far beyond +-2.55 turns.
  {
    bool exact = true;
    const int32_t cases[] = {0,
                             1,
                             -1,
                             65535,
                             65536,
                             -65536,
                             167000,
                             -167000,
                             3 * 65536 + 17,
                             -(3 * 65536 + 17),
                             4999 * 65536,
                             -4999 * 65536};
    for (int32_t acc : cases) {
      const int64_t want = (static_cast<int64_t>(acc) * 12868) >> 11;
      exact = exact && mechaduino::unwrapped_q1_q16(acc) == want;
    }
    check(exact, "q1 unwrap: exact for every case to +-4999 turns (no overflow at 2.55)");
  }

  // q1 = 0 is the hanging rest (the reading at boot), also after a new table, not wherever
  // the shaft is when the table arrives.
  {
    mechaduino::MechaduinoBoard b;
    g_stub.encoder_angle14 = 4000;  // at rest at power-up
    b.begin();
    int32_t q1 = 1;
    b.read_q1(&q1);
    check(q1 == 0, "q1 is 0 at the rest position at boot");
    g_stub.encoder_angle14 = 4000 + 2048;  // the shaft an eighth of a turn away
    check(b.calib_blob_write(blob, static_cast<uint16_t>(n)) == -1, "a valid table is taken");
    b.read_q1(&q1);
    const float q1_rad = static_cast<float>(q1) / 65536.0f;
    check(fabsf(q1_rad - 0.785398f) < 0.01f,
          "after the import q1 is the angle from the rest (pi/4)");
    // Three and a half turns forward in 1/64-turn steps: q1 follows, no wrap.
    for (int k = 0; k < 224; ++k) {
      g_stub.encoder_angle14 = static_cast<uint16_t>((g_stub.encoder_angle14 + 256) & 0x3FFF);
      b.read_q1(&q1);
    }
    const float turns = static_cast<float>(q1) / 65536.0f / 6.2831853f;
    check(fabsf(turns - 3.625f) < 0.01f, "q1 unwraps past 2.55 turns (3.625 turns)");
  }

  // A whole calibration run with a rotor that follows the coils: the table is measured in the
  // ticks, checked and stored by loop() (CalibrationRun::finish in service()), then used.
  {
    host_receive();
    host_send(cf);
    run(3);
    host_send(pr::CalibRun{});
    double rotor_e = 0.0;  // continuous electrical angle of the rotor, rad
    bool got_done = false;
    pr::CalibDone result;
    for (int i = 0; i < 20000 && !got_done; ++i) {
      for (int k = 0; k < 10; ++k) {
        TC5_Handler();
        const uint32_t set = PORT->Group[0].OUTSET.reg;
        const double a = (set & mechaduino::kBitIn1 ? 1.0 : -1.0) * TCC1->CCB[1].reg;
        const double b = (set & mechaduino::kBitIn3 ? 1.0 : -1.0) * TCC0->CCB[0].reg;
        if (TCC1->CCB[1].reg != 0 || TCC0->CCB[0].reg != 0) {
          double d = atan2(a, b) - rotor_e;
          d -= 2.0 * M_PI * floor((d + M_PI) / (2.0 * M_PI));
          rotor_e += d;  // to the nearest equilibrium
        }
        const double turns = rotor_e / (2.0 * M_PI * 50.0);
        g_stub.encoder_angle14 =
            static_cast<uint16_t>(static_cast<int64_t>(floor(turns * 16384.0 + 0.5)) & 0x3FFF);
      }
      loop();
      ++g_stub.millis;
      got_done = find(host_receive(), &result);
    }
    check(got_done && result.result == pr::CalibResult::OK && result.steps == 200 &&
              result.detail_value < 0.01f,
          "a calibration run with a following rotor: CALIB_DONE OK, checked in loop()");
    uint8_t stored[flaplab::calib_blob_bytes(200)];
    mechaduino::flash_store_read(stored, sizeof stored);
    flaplab::CalibTable parsed;
    check(flaplab::calib_parse_blob(stored, sizeof stored, 200, &parsed) == -1 &&
              parsed.direction == 1,
          "the measured table is stored in flash and valid");
    host_send(pr::GetStatus{});
    run(3);
    check(find(host_receive(), &st) && st.state == pr::State::IDLE && st.faults == 0,
          "after the run: IDLE, no fault");
  }

  // The Mechaduino board passes the checks every backend passes (board_conformance.h).
  {
    mechaduino::MechaduinoBoard b;
    b.begin();
    const flaplab_test::ConformanceProbe probe{
        [](void*) { return static_cast<int32_t>(TCC0->CCB[0].reg + TCC1->CCB[1].reg); }, nullptr,
        blob, static_cast<uint16_t>(n)};
    const uint32_t primask = __get_PRIMASK();
    flaplab_test::check_board_conforms(b, probe, check);
    check(__get_PRIMASK() == primask,
          "conformance (Mechaduino): lock/unlock restore the interrupt mask");
  }

  printf("firmware board layer (Arduino stub): %d passed, %d failed\n", g_passed, g_failed);
  return g_failed ? 1 : 0;
}
