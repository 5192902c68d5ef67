// Little-endian load/store of the wire's scalar types (protocol/SPEC.md "Conventions").
//
// Byte-by-byte shifts, so the result is the same on any host endianness and any alignment of p.
// Signed values travel as two's complement; f32 as its IEEE-754 binary32 bit pattern (NaN
// payloads and -0.0 are carried exactly). Callers guarantee p points to enough bytes.
#ifndef FLAPLAB_PROTOCOL_WIRE_H
#define FLAPLAB_PROTOCOL_WIRE_H

#include <stdint.h>
#include <string.h>

namespace flaplab::protocol::wire {

inline void put_u8(uint8_t* p, uint8_t v) {
  p[0] = v;
}
inline void put_u16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
inline void put_u32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
inline void put_u64(uint8_t* p, uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
inline void put_i8(uint8_t* p, int8_t v) {
  put_u8(p, static_cast<uint8_t>(v));
}
inline void put_i16(uint8_t* p, int16_t v) {
  put_u16(p, static_cast<uint16_t>(v));
}
inline void put_i32(uint8_t* p, int32_t v) {
  put_u32(p, static_cast<uint32_t>(v));
}
inline void put_i64(uint8_t* p, int64_t v) {
  put_u64(p, static_cast<uint64_t>(v));
}
inline void put_f32(uint8_t* p, float v) {
  uint32_t bits;
  memcpy(&bits, &v, sizeof bits);
  put_u32(p, bits);
}

inline uint8_t get_u8(const uint8_t* p) {
  return p[0];
}
inline uint16_t get_u16(const uint8_t* p) {
  return static_cast<uint16_t>(p[0] | (static_cast<uint16_t>(p[1]) << 8));
}
inline uint32_t get_u32(const uint8_t* p) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline uint64_t get_u64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline int8_t get_i8(const uint8_t* p) {
  return static_cast<int8_t>(get_u8(p));
}
inline int16_t get_i16(const uint8_t* p) {
  return static_cast<int16_t>(get_u16(p));
}
inline int32_t get_i32(const uint8_t* p) {
  return static_cast<int32_t>(get_u32(p));
}
inline int64_t get_i64(const uint8_t* p) {
  return static_cast<int64_t>(get_u64(p));
}
inline float get_f32(const uint8_t* p) {
  const uint32_t bits = get_u32(p);
  float v;
  memcpy(&v, &bits, sizeof v);
  return v;
}

}  // namespace flaplab::protocol::wire

#endif  // FLAPLAB_PROTOCOL_WIRE_H
