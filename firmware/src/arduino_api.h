// The Arduino SAMD core's API for the board layer: include this, never <Arduino.h> directly.
// The core's USB/USBCore.h (pulled in by Arduino.h) defines the USB request number as a bare
// macro, `#define GET_STATUS 0`, which would rewrite the protocol's MsgType::GET_STATUS wherever
// the two meet; only USBCore.cpp (compiled apart, in the framework) uses the macro, so it is
// dropped here.
#ifndef FLAPLAB_ARDUINO_API_H
#define FLAPLAB_ARDUINO_API_H

#include <Arduino.h>

#undef GET_STATUS

#endif  // FLAPLAB_ARDUINO_API_H
