#include "servo_pwm.h"

#include "arduino_api.h"
#include "pins.h"
#include "port_mux.h"

namespace mechaduino {

namespace {
volatile uint16_t g_pending_counts = 0;  // posted by loop(), taken by the overflow interrupt
volatile uint16_t g_cc_counts = 0;       // what CC0 holds (a TC's CC reads need a read sync)

void tc3_sync() {
  while (TC3->COUNT16.STATUS.bit.SYNCBUSY) {
  }
}

uint16_t clamp_counts(uint16_t c) {
  return c < kServoMinCounts ? kServoMinCounts : (c > kServoMaxCounts ? kServoMaxCounts : c);
}
}  // namespace

void servo_pwm_begin(uint16_t pulse_counts) {
  const uint16_t c = clamp_counts(pulse_counts);
  g_pending_counts = c;
  GCLK->CLKCTRL.reg = GCLK_CLKCTRL_CLKEN | GCLK_CLKCTRL_GEN_GCLK0 | GCLK_CLKCTRL_ID_TCC2_TC3;
  while (GCLK->STATUS.bit.SYNCBUSY) {
  }
  TC3->COUNT16.CTRLA.reg &= ~TC_CTRLA_ENABLE;
  tc3_sync();
  TC3->COUNT16.CTRLA.reg = TC_CTRLA_MODE_COUNT16 | TC_CTRLA_WAVEGEN_NPWM | TC_CTRLA_PRESCALER_DIV16;
  tc3_sync();
  TC3->COUNT16.CC[0].reg = c;
  tc3_sync();
  g_cc_counts = c;
  TC3->COUNT16.INTENSET.reg = TC_INTENSET_OVF;
  NVIC_SetPriority(TC3_IRQn, kIrqPriorityServo);
  NVIC_EnableIRQ(TC3_IRQn);
  TC3->COUNT16.CTRLA.reg |= TC_CTRLA_ENABLE;
  tc3_sync();
  port_a_to_function_e(kPortPinServo);
}

void servo_pwm_set(uint16_t pulse_counts) {
  g_pending_counts = clamp_counts(pulse_counts);
}

uint16_t servo_pwm_counts() {
  return g_cc_counts;
}

}  // namespace mechaduino

// The frame's start: the output has just gone high, the earliest falling edge is 500 us away.
// The new width is written only while the count is still below both edges (a margin for the
// write's synchronisation); an interrupt held off that long (the CPU stalls on flash while
// NVMCTRL erases a row) leaves this frame as it was and the next one takes the new width.
extern "C" void TC3_Handler() {
  namespace m = mechaduino;
  TC3->COUNT16.INTFLAG.reg = TC_INTFLAG_OVF;
  const uint16_t c = m::g_pending_counts;
  if (m::g_cc_counts == c) return;
  TC3->COUNT16.READREQ.reg = TC_READREQ_RREQ | TC_READREQ_ADDR(0x10);  // COUNT
  m::tc3_sync();
  if (TC3->COUNT16.COUNT.reg >= m::kServoMinCounts - m::kServoWriteMarginCounts) return;
  TC3->COUNT16.CC[0].reg = c;
  m::tc3_sync();
  m::g_cc_counts = c;
}
