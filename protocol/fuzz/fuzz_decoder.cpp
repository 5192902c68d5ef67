// Fuzz harness of the C++ frame decoder (built with ASan + UBSan by `make protocol-fuzzer`).
//
//   fuzz_decoder --seed S --frames N      -> one JSON line of results on stdout
//
// Each iteration makes one valid frame (random type, seq, payload length and bytes), turns it
// into a damaged byte stream (one of the mutation kinds below), feeds the stream, a delimiter and
// then a fresh valid "sentinel" frame to the decoder, and checks:
//   - every FRAME_READY is genuine: its canonical encoding, with a CRC computed here bit by bit
//     and COBS done here by the textbook loop (both independent of the codec), occurs delimited in
//     the bytes fed — else corrupt_accepted;
//   - the sentinel is decoded, exactly, as the last event (back in sync after the delimiter) —
//     else desyncs.
// Crashes and undefined behaviour abort the process (sanitizers, -fno-sanitize-recover); the
// runner (run.py) counts them. Deterministic for a seed.
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <vector>

#include "protocol.h"

using namespace flaplab::protocol;

namespace {

struct Rng {
  uint64_t s;
  uint64_t next() {
    uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  uint32_t below(uint32_t n) { return static_cast<uint32_t>(next() % n); }
  uint8_t byte() { return static_cast<uint8_t>(next()); }
  bool chance(uint32_t percent) { return below(100) < percent; }
};

uint32_t ref_crc32(const uint8_t* p, size_t n) {
  uint32_t c = 0xFFFFFFFFu;
  for (size_t i = 0; i < n; ++i) {
    c ^= p[i];
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return ~c;
}

std::vector<uint8_t> ref_cobs(const std::vector<uint8_t>& in) {
  std::vector<uint8_t> out(1, 0);
  size_t code_at = 0;
  uint8_t code = 1;
  for (uint8_t b : in) {
    if (b == 0) {
      out[code_at] = code;
      code_at = out.size();
      out.push_back(0);
      code = 1;
    } else {
      out.push_back(b);
      if (++code == 0xFF) {
        out[code_at] = code;
        code_at = out.size();
        out.push_back(0);
        code = 1;
      }
    }
  }
  out[code_at] = code;
  return out;
}

// Reference wire bytes of header ‖ payload (without the delimiter).
std::vector<uint8_t> ref_encoded(uint8_t version, uint8_t type, uint16_t seq,
                                 const uint8_t* payload, size_t len) {
  std::vector<uint8_t> raw = {version, type, static_cast<uint8_t>(seq),
                              static_cast<uint8_t>(seq >> 8)};
  raw.insert(raw.end(), payload, payload + len);
  const uint32_t crc = ref_crc32(raw.data(), raw.size());
  for (int i = 0; i < 4; ++i) raw.push_back(static_cast<uint8_t>(crc >> (8 * i)));
  return ref_cobs(raw);
}

bool occurs_delimited(const std::vector<uint8_t>& stream, const std::vector<uint8_t>& enc) {
  if (enc.size() > stream.size()) return false;
  for (size_t i = 0; i + enc.size() < stream.size(); ++i) {
    if ((i == 0 || stream[i - 1] == 0) && stream[i + enc.size()] == 0 &&
        memcmp(&stream[i], enc.data(), enc.size()) == 0)
      return true;
  }
  return false;
}

struct Made {
  std::vector<uint8_t> wire;  // with delimiter
};

Made make_frame(Rng& r, uint16_t seq, size_t max_payload = MAX_PAYLOAD) {
  Header h;
  const MessageInfo& info = MESSAGES[r.below(sizeof MESSAGES / sizeof MESSAGES[0])];
  h.type = r.chance(90) ? static_cast<uint8_t>(info.type) : r.byte();
  h.version = r.chance(95) ? PROTOCOL_VERSION : r.byte();
  h.seq = seq;
  size_t len = r.chance(60) ? info.fixed_bytes : r.below(static_cast<uint32_t>(max_payload + 1));
  if (len > max_payload) len = max_payload;
  uint8_t payload[MAX_PAYLOAD];
  const bool sparse = r.chance(30);  // many zeros: many COBS blocks
  for (size_t i = 0; i < len; ++i) payload[i] = sparse && r.chance(60) ? 0 : r.byte();
  Made m;
  m.wire.resize(MAX_WIRE_BYTES);
  const size_t n = encode_frame(h, payload, len, m.wire.data(), m.wire.size());
  m.wire.resize(n);
  return m;
}

void mutate(Rng& r, std::vector<uint8_t>& s) {
  const uint32_t kind = r.below(11);
  switch (kind) {
    case 0: {  // random bytes
      s.resize(r.below(300));
      for (auto& b : s) b = r.byte();
      break;
    }
    case 1: {  // bit flips
      const uint32_t k = 1 + r.below(8);
      for (uint32_t i = 0; i < k && !s.empty(); ++i)
        s[r.below(static_cast<uint32_t>(s.size()))] ^= static_cast<uint8_t>(1u << r.below(8));
      break;
    }
    case 2: {  // byte replacements
      const uint32_t k = 1 + r.below(4);
      for (uint32_t i = 0; i < k && !s.empty(); ++i)
        s[r.below(static_cast<uint32_t>(s.size()))] = r.byte();
      break;
    }
    case 3:  // truncation
      s.resize(r.below(static_cast<uint32_t>(s.size()) + 1));
      break;
    case 4: {  // insertions and deletions
      const uint32_t k = 1 + r.below(4);
      for (uint32_t i = 0; i < k; ++i) {
        const size_t at = r.below(static_cast<uint32_t>(s.size()) + 1);
        if (r.chance(50) && at < s.size())
          s.erase(s.begin() + static_cast<long>(at));
        else
          s.insert(s.begin() + static_cast<long>(at), r.byte());
      }
      break;
    }
    case 5: {  // oversize: long runs without a delimiter
      s.resize(200 + r.below(600));
      for (auto& b : s) b = static_cast<uint8_t>(1 + r.below(255));
      break;
    }
    case 6:  // delimiter lost: glued to garbage
      if (!s.empty()) s.pop_back();
      for (uint32_t i = r.below(20); i > 0; --i) s.push_back(r.byte());
      break;
    case 7: {  // garbage before and after, with delimiters in it
      std::vector<uint8_t> g(r.below(40));
      for (auto& b : g) b = r.chance(10) ? 0 : r.byte();
      s.insert(s.begin(), g.begin(), g.end());
      for (uint32_t i = r.below(40); i > 0; --i) s.push_back(r.chance(10) ? 0 : r.byte());
      break;
    }
    case 8:  // intact
      break;
    case 9: {  // valid COBS around a corrupted body (the CRC path)
      if (s.size() < 2) break;
      // decode the (intact) frame with the reference rules, flip a body bit, re-encode
      std::vector<uint8_t> raw;
      size_t i = 0;
      const size_t end = s.size() - 1;
      while (i < end) {
        const uint8_t code = s[i++];
        for (uint8_t k = 1; k < code && i < end; ++k) raw.push_back(s[i++]);
        if (code < 0xFF && i < end) raw.push_back(0);
      }
      if (raw.empty()) break;
      raw[r.below(static_cast<uint32_t>(raw.size()))] ^= static_cast<uint8_t>(1u << r.below(8));
      s = ref_cobs(raw);
      s.push_back(0);
      break;
    }
    default: {  // short frames: COBS of 0..7 bytes
      std::vector<uint8_t> raw(r.below(8));
      for (auto& b : raw) b = r.byte();
      s = ref_cobs(raw);
      s.push_back(0);
      break;
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  uint64_t seed = 1, frames = 1000;
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!strcmp(argv[i], "--seed")) seed = strtoull(argv[i + 1], nullptr, 0);
    if (!strcmp(argv[i], "--frames")) frames = strtoull(argv[i + 1], nullptr, 0);
  }
  Rng r{seed * 0x2545F4914F6CDD1Dull + 1};
  FrameDecoder d;
  uint64_t corrupt = 0, desyncs = 0, accepted = 0, mutated_accepted = 0, bytes = 0;
  uint64_t statuses[6] = {};
  uint16_t seq = 0;
  std::vector<uint8_t> fed;
  for (uint64_t it = 0; it < frames; ++it) {
    Made f = make_frame(r, seq++);
    const std::vector<uint8_t> original = f.wire;
    std::vector<uint8_t> stream = f.wire;
    mutate(r, stream);
    stream.push_back(0);
    // the sentinel: version and type valid, payload carries the iteration number
    Header sh;
    sh.type = static_cast<uint8_t>(MsgType::PING);
    sh.seq = seq++;
    uint8_t sp[4];
    wire::put_u32(sp, static_cast<uint32_t>(it));
    uint8_t sentinel[MAX_WIRE_BYTES];
    const size_t sn = encode_frame(sh, sp, 4, sentinel, sizeof sentinel);
    fed.assign(stream.begin(), stream.end());
    fed.insert(fed.end(), sentinel, sentinel + sn);
    bytes += fed.size();

    bool last_was_sentinel = false;
    for (uint8_t b : fed) {
      const DecodeStatus s = d.push(b);
      if (s == DecodeStatus::NEED_MORE) continue;
      ++statuses[static_cast<int>(s)];
      last_was_sentinel = false;
      if (s != DecodeStatus::FRAME_READY) continue;
      ++accepted;
      const FrameView& v = d.frame();
      const std::vector<uint8_t> enc =
          ref_encoded(v.header.version, v.header.type, v.header.seq, v.payload, v.payload_len);
      if (!occurs_delimited(fed, enc)) {
        ++corrupt;
        continue;
      }
      std::vector<uint8_t> enc_d(enc);
      enc_d.push_back(0);
      const bool is_sentinel = v.header.type == sh.type && v.header.seq == sh.seq &&
                               v.payload_len == 4 && memcmp(v.payload, sp, 4) == 0 &&
                               v.header.version == PROTOCOL_VERSION;
      if (is_sentinel) {
        last_was_sentinel = true;
      } else if (enc_d != original) {
        ++mutated_accepted;  // a damaged frame whose CRC happens to hold: allowed, rare
      }
    }
    if (!last_was_sentinel) ++desyncs;
  }
  const DecoderCounters& c = d.counters();
  printf(
      "{\"seed\": %llu, \"frames\": %llu, \"bytes\": %llu, \"accepted\": %llu, "
      "\"corrupt_accepted\": %llu, \"desyncs\": %llu, \"mutated_accepted\": %llu, "
      "\"frame_ready\": %llu, \"cobs_errors\": %llu, \"length_errors\": %llu, "
      "\"crc_errors\": %llu, \"overflows\": %llu, \"counters_agree\": %s}\n",
      static_cast<unsigned long long>(seed), static_cast<unsigned long long>(frames),
      static_cast<unsigned long long>(bytes), static_cast<unsigned long long>(accepted),
      static_cast<unsigned long long>(corrupt), static_cast<unsigned long long>(desyncs),
      static_cast<unsigned long long>(mutated_accepted),
      static_cast<unsigned long long>(statuses[1]), static_cast<unsigned long long>(statuses[2]),
      static_cast<unsigned long long>(statuses[3]), static_cast<unsigned long long>(statuses[4]),
      static_cast<unsigned long long>(statuses[5]),
      (c.frames == statuses[1] && c.cobs_errors == statuses[2] && c.length_errors == statuses[3] &&
       c.crc_errors == statuses[4] && c.overflows == statuses[5])
          ? "true"
          : "false");
  return 0;
}
