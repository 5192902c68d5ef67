// The fixed-rate control loop on TC5 (the stock Mechaduino's loop timer): 48 MHz / 7385 =
// 6499.66 Hz, match-frequency mode, interrupt on compare 0. TC5_Handler (main.cpp) runs the
// core tick; a compare flag already set again when the tick ends is a loop overrun. Priority 0,
// above USB and the servo's frame interrupt (1), so neither delays a tick (pins.h).
#ifndef FLAPLAB_LOOP_TIMER_H
#define FLAPLAB_LOOP_TIMER_H

#include <stdint.h>

namespace mechaduino {

void loop_timer_begin();
// In the ISR: acknowledge this period's interrupt.
void loop_timer_ack();
// In the ISR, after the tick: true if the next period already began (the tick overran).
bool loop_timer_overran();

}  // namespace mechaduino

#endif  // FLAPLAB_LOOP_TIMER_H
