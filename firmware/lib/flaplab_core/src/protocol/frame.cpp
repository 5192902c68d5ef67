#include "frame.h"

#include "crc32.h"
#include "wire.h"

namespace flaplab::protocol {

size_t encode_frame(const Header& header, const uint8_t* payload, size_t payload_len, uint8_t* out,
                    size_t cap) {
  if (payload_len > MAX_PAYLOAD || cap < 1) return 0;
  uint8_t head[HEADER_BYTES];
  wire::put_u8(head, header.version);
  wire::put_u8(head + 1, header.type);
  wire::put_u16(head + 2, header.seq);
  uint32_t crc = crc32(head, HEADER_BYTES);
  crc = crc32(payload, payload_len, crc);
  uint8_t tail[CRC_BYTES];
  wire::put_u32(tail, crc);

  CobsWriter w(out, cap - 1);
  w.put(head, HEADER_BYTES);
  w.put(payload, payload_len);
  w.put(tail, CRC_BYTES);
  const size_t n = w.finish();
  if (n == 0) return 0;
  out[n] = 0x00;
  return n + 1;
}

const char* to_string(DecodeStatus s) {
  switch (s) {
    case DecodeStatus::NEED_MORE:
      return "NEED_MORE";
    case DecodeStatus::FRAME_READY:
      return "FRAME_READY";
    case DecodeStatus::COBS_ERROR:
      return "COBS_ERROR";
    case DecodeStatus::LENGTH_ERROR:
      return "LENGTH_ERROR";
    case DecodeStatus::CRC_ERROR:
      return "CRC_ERROR";
    case DecodeStatus::OVERFLOW_ERROR:
      return "OVERFLOW_ERROR";
  }
  return "?";
}

void FrameDecoder::reset() {
  len_ = 0;
  encoded_len_ = 0;
  overflow_ = false;
  cobs_.reset();
}

DecodeStatus FrameDecoder::push(uint8_t byte) {
  if (byte == 0x00) {
    const DecodeStatus s = finish();
    reset();
    return s;
  }
  if (overflow_) return DecodeStatus::NEED_MORE;
  if (encoded_len_ == MAX_ENCODED_BYTES) {
    overflow_ = true;  // discard until the next delimiter
    return DecodeStatus::NEED_MORE;
  }
  ++encoded_len_;
  const int out = cobs_.step(byte);
  // encoded_len_ <= MAX_ENCODED_BYTES and the first byte yields nothing, so len_ < sizeof buf_.
  if (out >= 0) buf_[len_++] = static_cast<uint8_t>(out);
  return DecodeStatus::NEED_MORE;
}

DecodeStatus FrameDecoder::finish() {
  if (overflow_) {
    ++counters_.overflows;
    return DecodeStatus::OVERFLOW_ERROR;
  }
  if (encoded_len_ == 0) return DecodeStatus::NEED_MORE;  // empty frame: ignored
  if (!cobs_.complete()) {
    ++counters_.cobs_errors;
    return DecodeStatus::COBS_ERROR;
  }
  if (len_ < MIN_FRAME_BYTES) {
    ++counters_.length_errors;
    return DecodeStatus::LENGTH_ERROR;
  }
  const size_t body = len_ - CRC_BYTES;
  if (crc32(buf_, body) != wire::get_u32(buf_ + body)) {
    ++counters_.crc_errors;
    return DecodeStatus::CRC_ERROR;
  }
  frame_.header.version = buf_[0];
  frame_.header.type = buf_[1];
  frame_.header.seq = wire::get_u16(buf_ + 2);
  frame_.payload = buf_ + HEADER_BYTES;
  frame_.payload_len = body - HEADER_BYTES;
  ++counters_.frames;
  return DecodeStatus::FRAME_READY;
}

}  // namespace flaplab::protocol
