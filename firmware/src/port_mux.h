// Hands a port A pin to its peripheral function E (TC/TCC waveform outputs on the SAMD21).
#ifndef FLAPLAB_PORT_MUX_H
#define FLAPLAB_PORT_MUX_H

#include <stdint.h>

namespace mechaduino {

void port_a_to_function_e(uint32_t port_pin);

}  // namespace mechaduino

#endif  // FLAPLAB_PORT_MUX_H
