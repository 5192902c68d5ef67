#include "port_mux.h"

#include "arduino_api.h"

namespace mechaduino {

void port_a_to_function_e(uint32_t port_pin) {
  PORT->Group[0].PINCFG[port_pin].reg |= PORT_PINCFG_PMUXEN;
  const uint8_t pmux = PORT->Group[0].PMUX[port_pin >> 1].reg;
  PORT->Group[0].PMUX[port_pin >> 1].reg =
      (port_pin & 1u) ? static_cast<uint8_t>((pmux & 0x0Fu) | PORT_PMUX_PMUXO_E)
                      : static_cast<uint8_t>((pmux & 0xF0u) | PORT_PMUX_PMUXE_E);
}

}  // namespace mechaduino
