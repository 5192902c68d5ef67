// The one interface between the portable core and a board (Mechaduino, SIL, test fakes): the
// tick's I/O (tick_io.h), the byte channel to the host (byte_channel.h), a critical section
// against the tick, and, for boards that have one, a calibrator (calibrator.h). A backend
// implements what it has; firmware/test/board_conformance.h is what every backend passes.
//
// Contexts: "tick" methods are called from Core::tick() (the board's fixed-rate timer interrupt
// on the Mechaduino); "loop" methods from Core::poll() (the Arduino loop()). The core never reads
// a clock: the tick count is its time, and the board tells it the true loop rate at construction.
#ifndef FLAPLAB_BOARD_H
#define FLAPLAB_BOARD_H

#include "byte_channel.h"
#include "calibrator.h"
#include "tick_io.h"

namespace flaplab {

class Board : public TickIo, public ByteChannel {
 public:
  // Critical section against the tick (interrupts off on the board; nothing on the SIL). Held
  // only for a few microseconds: a command's effect on the shared state, never a validation.
  virtual void lock() {}
  virtual void unlock() {}
  // Loop context, under the lock (with the tick count it is compared with): the board's own
  // free-running microsecond clock (wraps), independent of the tick's timer, for the measured
  // loop rate (DIAG). false: the board has none.
  virtual bool clock_us(uint32_t* us) const {
    (void)us;
    return false;
  }
  // Loop context: the encoder's diagnostics register as the tick last read it (the AS5047's
  // DIAAGC, 14 bits: MAGL 11, MAGH 10, COF 9, LF 8, AGC 7..0; DIAG). false: the board has none.
  virtual bool encoder_diagnostics(uint16_t* diag) const {
    (void)diag;
    return false;
  }
  // The board's calibrator, or nullptr (the core answers calibration commands UNSUPPORTED).
  virtual Calibrator* calibrator() { return nullptr; }
  const Calibrator* calibrator() const { return const_cast<Board*>(this)->calibrator(); }
  // A simulated board that can start again as the simulation keyed (episode, attempt) (the
  // SIL, SPEC 8.3): restart_supported() true, and restart() (loop context, after the core reset
  // its controller) starts the plant and the link's fault draws of that key. A real board has
  // neither (SIL_RESTART: UNSUPPORTED).
  virtual bool restart_supported() const { return false; }
  virtual void restart(uint32_t episode, uint32_t attempt) {
    (void)episode;
    (void)attempt;
  }

 protected:
  ~Board() = default;
};

}  // namespace flaplab

#endif  // FLAPLAB_BOARD_H
