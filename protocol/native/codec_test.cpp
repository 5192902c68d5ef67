// Native unit tests of the C++ codec's own API (the shared vectors, round trips against the
// Python codec and the fuzzing are driven from tests/protocol/ through vector_driver.cpp).
// Plain asserts that print the failing check; exit status 0 = all passed.
#include <stdio.h>
#include <string.h>

#include "protocol.h"

using namespace flaplab::protocol;

static int g_failed = 0;
static int g_checks = 0;
#define CHECK(cond)                                                            \
  do {                                                                         \
    ++g_checks;                                                                \
    if (!(cond)) {                                                             \
      ++g_failed;                                                              \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
    }                                                                          \
  } while (0)

static DecodeStatus feed(FrameDecoder& d, const uint8_t* p, size_t n) {
  DecodeStatus last = DecodeStatus::NEED_MORE;
  for (size_t i = 0; i < n; ++i) {
    const DecodeStatus s = d.push(p[i]);
    if (s != DecodeStatus::NEED_MORE) last = s;
  }
  return last;
}

static void crc_matches_its_check_value() {
  const uint8_t check[] = {'1', '2', '3', '4', '5', '6', '7', '8', '9'};
  CHECK(crc32(check, sizeof check) == CRC32_CHECK_VALUE);
  CHECK(crc32(check + 4, 5, crc32(check, 4)) == CRC32_CHECK_VALUE);  // incremental
  CHECK(crc32(nullptr, 0) == 0);
}

static void cobs_encodes_the_textbook_cases() {
  struct Case {
    uint8_t in[8];
    size_t n;
    uint8_t out[10];
    size_t m;
  };
  const Case cases[] = {
      {{0}, 0, {0x01}, 1},
      {{0x00}, 1, {0x01, 0x01}, 2},
      {{0x00, 0x00}, 2, {0x01, 0x01, 0x01}, 3},
      {{0x11, 0x22, 0x00, 0x33}, 4, {0x03, 0x11, 0x22, 0x02, 0x33}, 5},
      {{0x11, 0x00, 0x00, 0x00}, 4, {0x02, 0x11, 0x01, 0x01, 0x01}, 5},
  };
  for (const Case& c : cases) {
    uint8_t out[16];
    CHECK(cobs_encode(c.in, c.n, out, sizeof out) == c.m);
    CHECK(memcmp(out, c.out, c.m) == 0);
  }
  uint8_t out[4];
  const uint8_t in[4] = {1, 2, 3, 4};
  CHECK(cobs_encode(in, 4, out, 4) == 0);  // needs 5
}

static void cobs_handles_full_254_byte_blocks() {
  uint8_t in[254 + 1 + 254];
  for (size_t i = 0; i < sizeof in; ++i) in[i] = static_cast<uint8_t>(1 + i % 200);
  uint8_t out[600];
  // exactly 254 nonzero bytes: FF + 254, no trailing empty block
  CHECK(cobs_encode(in, 254, out, sizeof out) == 255);
  CHECK(out[0] == 0xFF);
  CHECK(cobs_encode(in, 254, out, 255) == 255);
  CHECK(cobs_encode(in, 254, out, 254) == 0);
  // 255 nonzero bytes: FF + 254, 02 + 1
  CHECK(cobs_encode(in, 255, out, sizeof out) == 257);
  CHECK(out[255] == 0x02);
  // decode what was encoded through the stream decoder
  in[254] = 0;
  const size_t n = cobs_encode(in, sizeof in, out, sizeof out);
  CHECK(n == cobs_max_encoded(sizeof in) - 1 || n == cobs_max_encoded(sizeof in));
  CobsStreamDecoder d;
  d.reset();
  uint8_t back[sizeof in];
  size_t len = 0;
  for (size_t i = 0; i < n; ++i) {
    const int b = d.step(out[i]);
    if (b >= 0 && len < sizeof back) back[len++] = static_cast<uint8_t>(b);
  }
  CHECK(d.complete());
  CHECK(len == sizeof in);
  CHECK(memcmp(back, in, sizeof in) == 0);
}

static void frame_round_trips_through_the_decoder() {
  uint8_t payload[MAX_PAYLOAD];
  for (size_t i = 0; i < sizeof payload; ++i) payload[i] = static_cast<uint8_t>(i * 7);
  const size_t lens[] = {0, 1, 4, 148, MAX_PAYLOAD};
  for (size_t len : lens) {
    uint8_t wire[MAX_WIRE_BYTES];
    Header h;
    h.type = 0x14;
    h.seq = 0xBEEF;
    const size_t n = encode_frame(h, payload, len, wire, sizeof wire);
    CHECK(n > 0 && n <= wire_bytes_max(len));
    CHECK(wire[n - 1] == 0);
    for (size_t i = 0; i + 1 < n; ++i) CHECK(wire[i] != 0);
    FrameDecoder d;
    CHECK(feed(d, wire, n) == DecodeStatus::FRAME_READY);
    const FrameView& f = d.frame();
    CHECK(f.header.version == PROTOCOL_VERSION && f.header.type == 0x14 && f.header.seq == 0xBEEF);
    CHECK(f.payload_len == len);
    CHECK(len == 0 || memcmp(f.payload, payload, len) == 0);
  }
  uint8_t wire[MAX_WIRE_BYTES + 8];
  CHECK(encode_frame(Header{}, payload, MAX_PAYLOAD + 1, wire, sizeof wire) == 0);
  CHECK(encode_frame(Header{}, payload, 10, wire, 10) == 0);
}

static void decoder_reports_each_error_once_and_resyncs() {
  uint8_t wire[MAX_WIRE_BYTES];
  const uint8_t payload[4] = {1, 2, 3, 4};
  Header h;
  h.type = 0x11;
  const size_t n = encode_frame(h, payload, 4, wire, sizeof wire);
  FrameDecoder d;
  // bad CRC: flip a payload bit inside the COBS data (byte 6 is nonzero data here)
  uint8_t bad[MAX_WIRE_BYTES];
  memcpy(bad, wire, n);
  bad[6] ^= 0x40;
  CHECK(bad[6] != 0);
  CHECK(feed(d, bad, n) == DecodeStatus::CRC_ERROR);
  CHECK(d.counters().crc_errors == 1);
  // truncated frame: COBS block runs past the delimiter
  const uint8_t trunc[] = {0x05, 0x01, 0x02, 0x00};
  CHECK(feed(d, trunc, sizeof trunc) == DecodeStatus::COBS_ERROR);
  // decodes to fewer than 8 bytes
  const uint8_t short_frame[] = {0x04, 0x01, 0x02, 0x03, 0x00};
  CHECK(feed(d, short_frame, sizeof short_frame) == DecodeStatus::LENGTH_ERROR);
  // empty frames are ignored
  const uint8_t empty[] = {0x00, 0x00};
  CHECK(feed(d, empty, 2) == DecodeStatus::NEED_MORE);
  // oversize: 210 nonzero bytes, then the valid frame decodes
  for (int i = 0; i < 210; ++i) CHECK(d.push(0x55) == DecodeStatus::NEED_MORE);
  CHECK(d.push(0x00) == DecodeStatus::OVERFLOW_ERROR);
  CHECK(feed(d, wire, n) == DecodeStatus::FRAME_READY);
  CHECK(d.counters().frames == 1 && d.counters().cobs_errors == 1 &&
        d.counters().length_errors == 1 && d.counters().overflows == 1);
  CHECK(d.counters().framing_errors() == 3);
  // garbage without delimiter right before a frame makes that frame bad; the next one is good
  const uint8_t garbage[] = {0x31, 0x32};
  feed(d, garbage, 2);
  CHECK(feed(d, wire, n) != DecodeStatus::FRAME_READY);
  CHECK(feed(d, wire, n) == DecodeStatus::FRAME_READY);
  // reset() drops a partial frame
  feed(d, garbage, 2);
  d.reset();
  CHECK(feed(d, wire, n) == DecodeStatus::FRAME_READY);
}

static void messages_pack_unpack_and_check() {
  LoadTrajectory t;
  t.episode_id = 42;
  t.frequency_hz = 1.5f;
  t.unrecorded_half_periods = 1;
  t.recorded_periods = 1;
  t.q1_coeffs_rad[0] = 0.25f;
  t.q2_coeffs_rad[16] = -0.5f;
  uint8_t wire[wire_bytes_max(LoadTrajectory::MAX_BYTES)];
  const size_t n = encode_message(t, 7, wire, sizeof wire);
  CHECK(n > 0);
  FrameDecoder d;
  CHECK(feed(d, wire, n) == DecodeStatus::FRAME_READY);
  const MessageCheck c = check_message(d.frame(), Sender::HOST);
  CHECK(c.ok && c.info != nullptr && c.info->type == MsgType::LOAD_TRAJECTORY);
  CHECK(!check_message(d.frame(), Sender::DEVICE).ok);
  CHECK(check_message(d.frame(), Sender::DEVICE).code == NackCode::UNKNOWN_TYPE);
  LoadTrajectory back;
  CHECK(decode_message(d.frame(), back));
  CHECK(back.episode_id == 42 && back.frequency_hz == 1.5f && back.q1_coeffs_rad[0] == 0.25f &&
        back.q2_coeffs_rad[16] == -0.5f && back.recorded_periods == 1);
  Ack a;
  CHECK(!decode_message(d.frame(), a));  // wrong type

  // length rules: fixed, and a bytes tail between fixed and fixed + max_len
  uint8_t buf[MAX_PAYLOAD] = {};
  Ping p;
  CHECK(unpack(buf, 4, p) && !unpack(buf, 3, p) && !unpack(buf, 5, p));
  Log l;
  CHECK(unpack(buf, 1, l) && l.text_len == 0);
  CHECK(unpack(buf, 97, l) && l.text_len == 96);
  CHECK(!unpack(buf, 98, l) && !unpack(buf, 0, l));
  size_t len = 0;
  l.text_len = 97;
  CHECK(!pack(l, buf, sizeof buf, len));
  l.text_len = 5;
  CHECK(pack(l, buf, sizeof buf, len) && len == 6);
  CHECK(!pack(l, buf, 5, len));
  GetInfo gi;
  CHECK(pack(gi, buf, 0, len) && len == 0);
  CHECK(encode_message(gi, 0, wire, sizeof wire) > 0);

  // a frame of another protocol version is BAD_VERSION before anything else
  Header h;
  h.version = PROTOCOL_VERSION + 1;
  h.type = 0xEE;
  const size_t m = encode_frame(h, buf, 3, wire, sizeof wire);
  CHECK(feed(d, wire, m) == DecodeStatus::FRAME_READY);
  CHECK(check_message(d.frame(), Sender::HOST).code == NackCode::BAD_VERSION);
  CHECK(find_message(0xEE) == nullptr && find_message(0x01) != nullptr);
  CHECK(fault_mask(FaultBit::WATCHDOG) == 2u);
  CHECK(strcmp(to_string(State::RECORD), "RECORD") == 0);
}

int main() {
  crc_matches_its_check_value();
  cobs_encodes_the_textbook_cases();
  cobs_handles_full_254_byte_blocks();
  frame_round_trips_through_the_decoder();
  decoder_reports_each_error_once_and_resyncs();
  messages_pack_unpack_and_check();
  printf("codec_test: %d checks, %d failed\n", g_checks, g_failed);
  return g_failed == 0 ? 0 : 1;
}
