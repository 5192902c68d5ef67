// The byte link to the host (USB CDC on the Mechaduino, bounded buffers on the SIL). Loop
// context only; never blocks.
#ifndef FLAPLAB_BYTE_CHANNEL_H
#define FLAPLAB_BYTE_CHANNEL_H

#include <stddef.h>
#include <stdint.h>

namespace flaplab {

class ByteChannel {
 public:
  // Bytes received from the host; returns the count copied (0 when none), at most cap.
  virtual size_t serial_read(uint8_t* buf, size_t cap) = 0;
  // Hands bytes to the host link; returns how many were taken (possibly fewer, 0 when the link
  // is full or down), never more than n.
  virtual size_t serial_write(const uint8_t* buf, size_t n) = 0;
  // Host bytes lost because the receive buffer had no room, since boot (0 where the transport
  // holds the host back, as USB does).
  virtual uint32_t serial_rx_dropped() const { return 0; }

 protected:
  ~ByteChannel() = default;
};

}  // namespace flaplab

#endif  // FLAPLAB_BYTE_CHANNEL_H
