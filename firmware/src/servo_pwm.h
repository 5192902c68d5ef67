// The q2 servo pulse made by hardware: TC3 single-slope PWM (NPWM) on D10 = PA18 (TC3/WO[0],
// peripheral function E; shared/variant pin table: PWM3_CH0, TC3_CH0). GCLK0 48 MHz / 16 =
// 3 MHz count into the 16-bit counter's full range: a 21.845 ms frame (45.8 Hz, inside what
// hobby servos take) and 1/3 us of pulse resolution (0.045 degree on the DSS-M15S's 270 degrees
// over 2000 us). WO[0] is high from the counter's start until it matches CC0 (datasheet, TC
// single-slope PWM, up-counting), so the width is the timer's own: no interrupt stretches it.
// (The Arduino Servo library times the pulse in software in a TC4 interrupt at the control
// loop's priority: TC5's ticks stretched it by up to ~9 degrees of q2.)
//
// The SAMD21's TC has no buffered compare register, and a CC0 written below the running count
// would skip this frame's falling edge (a 21 ms pulse), so loop() only posts the new width; the
// overflow interrupt (TC3_Handler, at the frame's start, priority below TC5's) writes it.
#ifndef FLAPLAB_SERVO_PWM_H
#define FLAPLAB_SERVO_PWM_H

#include <stdint.h>

namespace mechaduino {

constexpr uint32_t kServoCountsPerUs = 3;                              // 48 MHz / 16
constexpr uint16_t kServoMinCounts = 500 * kServoCountsPerUs;          // 500 us
constexpr uint16_t kServoMaxCounts = 2500 * kServoCountsPerUs;         // 2500 us
constexpr uint16_t kServoWriteMarginCounts = 100 * kServoCountsPerUs;  // 100 us

// setup(): starts the frames at pulse_counts (1/3 us).
void servo_pwm_begin(uint16_t pulse_counts);
// Loop context: the pulse width of the frames from the next one on, 1/3 us, clamped to
// [kServoMinCounts, kServoMaxCounts].
void servo_pwm_set(uint16_t pulse_counts);
// The width the timer makes now (CC0), 1/3 us.
uint16_t servo_pwm_counts();

}  // namespace mechaduino

#endif  // FLAPLAB_SERVO_PWM_H
