// Mechaduino v0.1/v0.2 pins (shared/MECHADUINO.md) and the board's fixed numbers.
#ifndef FLAPLAB_MECHADUINO_PINS_H
#define FLAPLAB_MECHADUINO_PINS_H

#include <stdint.h>

#include "protocol/protocol_schema.h"

namespace mechaduino {

// A4954 coil direction inputs: Arduino pin and SAMD21 port A bit.
constexpr uint8_t kPinIn1 = 8, kPinIn2 = 7, kPinIn3 = 5, kPinIn4 = 6;
constexpr uint32_t kBitIn1 = 1u << 6, kBitIn2 = 1u << 21, kBitIn3 = 1u << 15, kBitIn4 = 1u << 20;
// VREF PWM: coil A on D9 = PA07 (TCC1/WO[1]), coil B on D4 = PA08 (TCC0/WO[0]).
constexpr uint8_t kPinVrefA = 9, kPinVrefB = 4;
constexpr uint32_t kPortPinVrefA = 7, kPortPinVrefB = 8;
// AS5047 chip select: A2 = PB09.
constexpr uint8_t kPinEncoderCs = 16;
constexpr uint32_t kBitEncoderCs = 1u << 9;
constexpr uint8_t kPinLed = 13;
constexpr uint8_t kPinServo = 10;  // q2 servo signal (3.3 V, free pin): D10 = PA18, TC3/WO[0]
constexpr uint32_t kPortPinServo = 18;

// NVIC priorities (Cortex-M0+: 0 highest .. 3). The control loop is alone at the top so nothing
// delays or stretches a tick; USB (the core sets it to 0 in USBDevice.init(), setup() lowers it)
// and the servo's frame interrupt share the next level; SysTick (millis) is 2, set by the core.
constexpr uint32_t kIrqPriorityLoop = 0;
constexpr uint32_t kIrqPriorityUsb = 1;
constexpr uint32_t kIrqPriorityServo = 1;

constexpr uint32_t kCpuHz = 48000000u;
constexpr uint32_t kLoopTimerTop = 7384u;             // TC5 MFRQ: period = 7385 cycles
constexpr float kLoopRateHz = 48000000.0f / 7385.0f;  // 6499.66 Hz, reported in HELLO
constexpr uint16_t kStepsPerRev = 200;                // 1.8 degree motor
constexpr uint32_t kPwmTop = 255;                     // 8-bit VREF PWM at 187.5 kHz
// The hard current maximum: 115 counts ~ 1 A (one count ~ 8.6 mA), the stock Mechaduino
// firmware's limit. The A4954 is rated 2 A peak but the board (no heatsink) does not sustain it;
// the core refuses an effort limit above this (SET_CONFIG). One value (messages.toml [units]),
// which the SIL reports too.
constexpr float kEffortMaxCounts = flaplab::protocol::EFFORT_MAX_COUNTS;
constexpr float kQ1HardLimitRad = 3.14159265f;
constexpr float kQ2HardLimitRad = 1.57079633f;
// DFRobot DSS-M15S: 500..2500 us over 270 degrees, 1500 us at q2 = 0; in the servo timer's
// 1/3 us counts (servo_pwm.h).
constexpr uint16_t kServoCenterCounts = 1500 * 3;
constexpr float kServoCountsPerRad = 3.0f * 2000.0f / 4.71238898f;

}  // namespace mechaduino

#endif  // FLAPLAB_MECHADUINO_PINS_H
