"""ADC and DAC (datasheet ch. 33, 35): only the set-up the Arduino core's init() writes
(prescaler, sampling, references, calibration); no conversion is modelled: a conversion start
(SWTRIG, DATA) is not declared, so an analogRead() stops the emulation with the register's name."""

from __future__ import annotations

from .regs import Peripheral


class Adc(Peripheral):
    name = "ADC"

    def __init__(self, base: int = 0x42004000) -> None:
        super().__init__(base)
        r = self.reg
        r("CTRLA", 0x00, 1)
        r("REFCTRL", 0x01, 1)
        r("AVGCTRL", 0x02, 1)
        r("SAMPCTRL", 0x03, 1)
        r("CTRLB", 0x04, 2)
        r("WINCTRL", 0x08, 1)
        r("INPUTCTRL", 0x10, 4)
        r("EVCTRL", 0x14, 1)
        r("INTENCLR", 0x16, 1, strobe=True, on_write=lambda v: None)
        r("INTENSET", 0x17, 1, strobe=True, on_write=lambda v: None)
        r("INTFLAG", 0x18, 1, strobe=True, on_write=lambda v: None)
        r("STATUS", 0x19, 1, mask=0)
        r("GAINCORR", 0x24, 2)
        r("OFFSETCORR", 0x26, 2)
        r("CALIB", 0x28, 2)
        r("DBGCTRL", 0x2A, 1)


class Dac(Peripheral):
    name = "DAC"

    def __init__(self, base: int = 0x42004800) -> None:
        super().__init__(base)
        r = self.reg
        r("CTRLA", 0x0, 1)
        r("CTRLB", 0x1, 1)
        r("EVCTRL", 0x2, 1)
        r("INTENCLR", 0x4, 1, strobe=True, on_write=lambda v: None)
        r("INTENSET", 0x5, 1, strobe=True, on_write=lambda v: None)
        r("INTFLAG", 0x6, 1, strobe=True, on_write=lambda v: None)
        r("STATUS", 0x7, 1, mask=0)
