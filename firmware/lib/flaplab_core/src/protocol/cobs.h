// COBS (Consistent Overhead Byte Stuffing), the byte stuffing of the wire protocol
// (protocol/SPEC.md "Framing"): the encoded form has no 0x00 byte, so 0x00 delimits frames and a
// receiver resynchronises at the next 0x00 after any corruption.
//
// Encoding: the data is cut at each 0x00 into blocks; each block is sent as a code byte
// (1 + block length, 1..0xFF) followed by the block's bytes; code 0xFF means 254 bytes with no
// zero after them. The zero implied after the last block is not part of the data. This encoder
// writes no empty block after a final 0xFF block (the same bytes as the Python `cobs` package).
// Overhead: at most 1 byte per 254 data bytes, plus 1.
#ifndef FLAPLAB_PROTOCOL_COBS_H
#define FLAPLAB_PROTOCOL_COBS_H

#include <stddef.h>
#include <stdint.h>

namespace flaplab::protocol {

// Largest COBS encoding of n data bytes (no delimiter).
constexpr size_t cobs_max_encoded(size_t n) {
  return n + n / 254 + 1;
}

// Incremental COBS encoder into a caller buffer, for encoding a frame from several pieces
// without copying them together first. Usage: CobsWriter w(out, cap); w.put(...)...; n =
// w.finish().
class CobsWriter {
 public:
  CobsWriter(uint8_t* out, size_t cap);
  // Appends data bytes. Once the buffer is too small the writer stays failed (finish() gives 0).
  void put(uint8_t byte);
  void put(const uint8_t* data, size_t n);
  // Closes the last block. Returns the encoded length (>= 1), or 0 if the buffer was too small.
  size_t finish();

 private:
  uint8_t* out_;
  size_t cap_;
  size_t code_pos_;  // where the open block's code byte goes
  size_t pos_;       // next write position
  uint8_t code_;     // 1 + bytes in the open block
  bool open_;        // false right after a full (0xFF) block: the next block is opened lazily
  bool failed_;
};

// One-shot encode of in[0..n) into out. Returns the encoded length, or 0 if cap is too small
// (cap >= cobs_max_encoded(n) always suffices). No delimiter is written.
size_t cobs_encode(const uint8_t* in, size_t n, uint8_t* out, size_t cap);

// Streaming COBS decoder state for one frame's encoded bytes (never 0x00: the frame layer
// handles delimiters). step() returns the decoded byte that an input byte yields, or -1 when it
// yields none (a code byte). At the delimiter, complete() says whether the last block was whole;
// if not, the frame is a COBS error.
class CobsStreamDecoder {
 public:
  void reset() {
    remaining_ = 0;
    code_ = 0xFF;
  }
  int step(uint8_t byte);  // byte != 0
  bool complete() const { return remaining_ == 0; }

 private:
  uint8_t remaining_ = 0;  // data bytes left in the current block
  uint8_t code_ = 0xFF;    // current block's code (0xFF before the first: no zero to insert)
};

}  // namespace flaplab::protocol

#endif  // FLAPLAB_PROTOCOL_COBS_H
