// Frames of the wire protocol (protocol/SPEC.md "Framing"):
//
//     wire = COBS(header ‖ payload ‖ crc) ‖ 0x00
//     header = u8 version, u8 type, u16 seq (little-endian)       4 bytes
//     payload = 0..MAX_PAYLOAD bytes, the message's fields         (layout: protocol_schema.h)
//     crc = CRC-32/ISO-HDLC of header ‖ payload, little-endian     4 bytes
//
// Sending: encode_frame() (or encode_message() in message.h) writes one whole frame, delimiter
// included, into a caller buffer. Receiving: feed every received byte to FrameDecoder::push();
// it returns FRAME_READY when a whole, CRC-checked frame is there (read it with frame()), an
// error status when a delimited frame was bad (drop it, it was counted), else NEED_MORE.
// The decoder never allocates, uses one fixed 208-byte buffer and resynchronises at every 0x00:
// whatever came before, the next valid frame after a delimiter is decoded.
#ifndef FLAPLAB_PROTOCOL_FRAME_H
#define FLAPLAB_PROTOCOL_FRAME_H

#include <stddef.h>
#include <stdint.h>

#include "cobs.h"
#include "protocol_schema.h"

namespace flaplab::protocol {

constexpr size_t HEADER_BYTES = 4;
constexpr size_t CRC_BYTES = 4;
constexpr size_t MIN_FRAME_BYTES = HEADER_BYTES + CRC_BYTES;                // empty payload
constexpr size_t MAX_FRAME_BYTES = HEADER_BYTES + MAX_PAYLOAD + CRC_BYTES;  // 208, before COBS
constexpr size_t MAX_ENCODED_BYTES = cobs_max_encoded(MAX_FRAME_BYTES);     // 209, no delimiter
constexpr size_t MAX_WIRE_BYTES = MAX_ENCODED_BYTES + 1;                    // 210, with 0x00

// Bytes encode_frame() needs at most for a payload of payload_len bytes (delimiter included).
constexpr size_t wire_bytes_max(size_t payload_len) {
  return cobs_max_encoded(HEADER_BYTES + payload_len + CRC_BYTES) + 1;
}

struct Header {
  uint8_t version = PROTOCOL_VERSION;
  uint8_t type = 0;  // a MsgType value (unchecked here: see check_message())
  uint16_t seq = 0;  // the sender's frame counter (SPEC.md "Sequence numbers")
};

// A received frame. payload points into the decoder's buffer: valid until the next push().
struct FrameView {
  Header header;
  const uint8_t* payload = nullptr;
  size_t payload_len = 0;
};

// Writes COBS(header ‖ payload ‖ crc) ‖ 0x00 to out. Returns the bytes written (> 0), or 0 —
// nothing usable written — if payload_len > MAX_PAYLOAD or cap < the encoded size
// (cap >= wire_bytes_max(payload_len) always suffices). payload may be null when payload_len is 0.
size_t encode_frame(const Header& header, const uint8_t* payload, size_t payload_len, uint8_t* out,
                    size_t cap);

enum class DecodeStatus : uint8_t {
  NEED_MORE = 0,  // no complete frame yet (also: an empty frame, 0x00 right after 0x00, is ignored)
  FRAME_READY,    // frame() holds a valid frame (COBS, length and CRC checked)
  COBS_ERROR,     // the last COBS block ran past the delimiter
  LENGTH_ERROR,   // decoded to fewer than MIN_FRAME_BYTES bytes
  CRC_ERROR,      // CRC mismatch
  OVERFLOW_ERROR,  // more than MAX_ENCODED_BYTES bytes before the delimiter (rest discarded)
};

inline bool is_error(DecodeStatus s) {
  return s >= DecodeStatus::COBS_ERROR;
}
const char* to_string(DecodeStatus s);

struct DecoderCounters {
  uint32_t frames = 0;  // FRAME_READY results
  uint32_t cobs_errors = 0;
  uint32_t length_errors = 0;
  uint32_t crc_errors = 0;
  uint32_t overflows = 0;
  uint32_t framing_errors() const { return cobs_errors + length_errors + overflows; }
};

class FrameDecoder {
 public:
  FrameDecoder() { reset(); }

  // Feeds one received byte. Statuses other than NEED_MORE come only on a delimiter (0x00).
  DecodeStatus push(uint8_t byte);

  // The frame of the last FRAME_READY; valid until the next push() or reset().
  const FrameView& frame() const { return frame_; }

  const DecoderCounters& counters() const { return counters_; }

  // Drops a partially received frame (e.g. after a port reset). Counters are kept.
  void reset();

  // True while bytes of an unfinished frame are held.
  bool in_frame() const { return encoded_len_ != 0 || overflow_; }

 private:
  DecodeStatus finish();

  uint8_t buf_[MAX_FRAME_BYTES];
  size_t len_ = 0;          // decoded bytes in buf_
  size_t encoded_len_ = 0;  // encoded bytes since the last delimiter (stops counting at the max)
  bool overflow_ = false;
  CobsStreamDecoder cobs_;
  FrameView frame_;
  DecoderCounters counters_;
};

}  // namespace flaplab::protocol

#endif  // FLAPLAB_PROTOCOL_FRAME_H
