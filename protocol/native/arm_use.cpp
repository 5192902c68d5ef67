// Instantiates every message's pack/unpack/encode/decode, so the Cortex-M0+ build of the codec
// (make protocol-arm) compiles all of the generated code with the firmware's flags.
#include "protocol.h"

namespace flaplab::protocol {

#define FLAPLAB_ARM_USE(S, NAME)                                                 \
  size_t arm_encode_##NAME(const S& m, uint16_t seq, uint8_t* out, size_t cap) { \
    return encode_message(m, seq, out, cap);                                     \
  }                                                                              \
  bool arm_decode_##NAME(const FrameView& f, S& m) {                             \
    return check_message(f, S::SENDER).ok && decode_message(f, m);               \
  }
FLAPLAB_PROTOCOL_MESSAGES(FLAPLAB_ARM_USE)
#undef FLAPLAB_ARM_USE

DecodeStatus arm_push(FrameDecoder& d, uint8_t b) {
  return d.push(b);
}

}  // namespace flaplab::protocol
