// flaplab firmware for the Mechaduino: the board layer around the portable core.
//   TC5 interrupt (loop_timer.h, 6499.66 Hz): Core::tick() -> read q1, references, PIDF,
//                                             effort and q2 command, episode bookkeeping
//   loop():                                   Core::poll() (protocol, USB) and board service
// Nothing in the interrupt prints, blocks or allocates.
#include "arduino_api.h"

#include "core.h"
#include "loop_timer.h"
#include "mechaduino_board.h"
#include "pins.h"

namespace {

mechaduino::MechaduinoBoard g_board;

const flaplab::DeviceInfo kInfo = {
    static_cast<uint8_t>(flaplab::protocol::DeviceKind::BOARD),
    {mechaduino::kLoopRateHz, mechaduino::kQ1HardLimitRad, mechaduino::kQ2HardLimitRad,
     mechaduino::kEffortMaxCounts},
    0.0f,  // gravity gain: rig-specific, set by the host (SET_CONFIG)
};

flaplab::Core g_core(g_board, kInfo);

}  // namespace

extern "C" void TC5_Handler() {
  mechaduino::loop_timer_ack();
  g_core.tick();
  if (mechaduino::loop_timer_overran() && !g_board.flash_busy()) g_core.note_loop_overrun();
}

void setup() {
  SerialUSB.begin(115200);  // the rate is ignored on native USB; never wait for the host here
  // The core's USBDevice.init() (before setup()) put USB at priority 0, the control loop's.
  NVIC_SetPriority(USB_IRQn, mechaduino::kIrqPriorityUsb);
  g_board.begin();
  g_core.boot();
  mechaduino::loop_timer_begin();
}

void loop() {
  g_core.poll();
  g_board.service();
  const flaplab::DeviceStatus st = g_core.status();
  g_board.show_status(st.state, st.faults, millis());
}
