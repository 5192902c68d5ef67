#include "loop_timer.h"

#include "arduino_api.h"

#include "pins.h"

namespace mechaduino {

namespace {
void tc5_sync() {
  while (TC5->COUNT16.STATUS.bit.SYNCBUSY) {
  }
}
}  // namespace

void loop_timer_begin() {
  GCLK->CLKCTRL.reg = GCLK_CLKCTRL_CLKEN | GCLK_CLKCTRL_GEN_GCLK0 | GCLK_CLKCTRL_ID_TC4_TC5;
  while (GCLK->STATUS.bit.SYNCBUSY) {
  }
  TC5->COUNT16.CTRLA.reg &= ~TC_CTRLA_ENABLE;
  tc5_sync();
  TC5->COUNT16.CTRLA.reg = TC_CTRLA_MODE_COUNT16 | TC_CTRLA_WAVEGEN_MFRQ | TC_CTRLA_PRESCALER_DIV1;
  tc5_sync();
  TC5->COUNT16.CC[0].reg = static_cast<uint16_t>(kLoopTimerTop);
  tc5_sync();
  TC5->COUNT16.INTENSET.reg = TC_INTENSET_MC0;
  NVIC_SetPriority(TC5_IRQn, kIrqPriorityLoop);  // alone at the top (pins.h)
  NVIC_EnableIRQ(TC5_IRQn);
  TC5->COUNT16.CTRLA.reg |= TC_CTRLA_ENABLE;
  tc5_sync();
}

void loop_timer_ack() {
  TC5->COUNT16.INTFLAG.reg = TC_INTFLAG_MC0;
}

bool loop_timer_overran() {
  return (TC5->COUNT16.INTFLAG.reg & TC_INTFLAG_MC0) != 0;
}

}  // namespace mechaduino
