#include "a4954.h"

#include "arduino_api.h"

#include "fixed_point.h"
#include "pins.h"
#include "port_mux.h"

namespace mechaduino {

namespace {

void pwm_timer_begin(Tcc* tcc) {
  tcc->CTRLA.reg &= ~TCC_CTRLA_ENABLE;
  while (tcc->SYNCBUSY.reg & TCC_SYNCBUSY_ENABLE) {
  }
  tcc->WAVE.reg = TCC_WAVE_WAVEGEN_NPWM;  // single-slope PWM
  while (tcc->SYNCBUSY.reg & TCC_SYNCBUSY_WAVE) {
  }
  tcc->PER.reg = kPwmTop;  // 48 MHz / 256 = 187.5 kHz
  while (tcc->SYNCBUSY.reg & TCC_SYNCBUSY_PER) {
  }
  tcc->CC[0].reg = 0;
  tcc->CC[1].reg = 0;
  tcc->CTRLA.reg = TCC_CTRLA_PRESCALER_DIV1 | TCC_CTRLA_ENABLE;
  while (tcc->SYNCBUSY.reg & TCC_SYNCBUSY_ENABLE) {
  }
}

inline void set_pins(uint32_t set, uint32_t clear) {
  PORT->Group[0].OUTSET.reg = set;
  PORT->Group[0].OUTCLR.reg = clear;
}

}  // namespace

void A4954::begin() {
  const uint8_t in_pins[4] = {kPinIn1, kPinIn2, kPinIn3, kPinIn4};
  for (uint8_t p : in_pins) {
    pinMode(p, OUTPUT);
    digitalWrite(p, LOW);
  }
  // GCLK0 (48 MHz) to TCC0/TCC1.
  GCLK->CLKCTRL.reg = GCLK_CLKCTRL_CLKEN | GCLK_CLKCTRL_GEN_GCLK0 | GCLK_CLKCTRL_ID_TCC0_TCC1;
  while (GCLK->STATUS.bit.SYNCBUSY) {
  }
  pwm_timer_begin(TCC0);
  pwm_timer_begin(TCC1);
  port_a_to_function_e(kPortPinVrefA);
  port_a_to_function_e(kPortPinVrefB);
  off();
}

void A4954::set_vector(uint32_t theta_bam, int32_t current_q8) {
  const int32_t mag = current_q8 >> 8;  // counts
  const int32_t a = (mag * flaplab::sin_q15(theta_bam)) >> 15;
  const int32_t b = (mag * flaplab::cos_q15(theta_bam)) >> 15;
  // Coil A: IN1/IN2 by the sign of a; coil B: IN3/IN4 by the sign of b.
  set_pins((a >= 0 ? kBitIn1 : kBitIn2) | (b >= 0 ? kBitIn3 : kBitIn4),
           (a >= 0 ? kBitIn2 : kBitIn1) | (b >= 0 ? kBitIn4 : kBitIn3));
  TCC1->CCB[1].reg = static_cast<uint32_t>(a >= 0 ? a : -a);  // buffered: applied at the period end
  TCC0->CCB[0].reg = static_cast<uint32_t>(b >= 0 ? b : -b);
}

void A4954::off() {
  TCC1->CCB[1].reg = 0;
  TCC0->CCB[0].reg = 0;
  set_pins(0, kBitIn1 | kBitIn2 | kBitIn3 | kBitIn4);
}

}  // namespace mechaduino
