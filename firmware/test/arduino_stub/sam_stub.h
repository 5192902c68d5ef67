// The SAMD21 registers the board layer programs, as in the CMSIS device headers (samd21g18a.h
// and component/{port,gclk,tc,tcc,nvmctrl}.h): same type, member and macro names; register
// blocks are plain memory here (stub.cpp). Plus the CMSIS-Core intrinsics it calls.
#ifndef FLAPLAB_SAM_STUB_H
#define FLAPLAB_SAM_STUB_H

#include <stdint.h>

#define __IO volatile

// ---- CMSIS-Core ----
typedef enum IRQn { USB_IRQn = 7, TC3_IRQn = 18, TC5_IRQn = 20 } IRQn_Type;
void NVIC_EnableIRQ(IRQn_Type IRQn);
void NVIC_SetPriority(IRQn_Type IRQn, uint32_t priority);
uint32_t __get_PRIMASK(void);
void __set_PRIMASK(uint32_t priMask);
void __disable_irq(void);
void __enable_irq(void);

// ---- PORT ----
typedef union {
  struct {
    uint8_t PMUXEN : 1;
    uint8_t INEN : 1;
    uint8_t PULLEN : 1;
    uint8_t : 3;
    uint8_t DRVSTR : 1;
    uint8_t : 1;
  } bit;
  uint8_t reg;
} PORT_PINCFG_Type;
typedef union {
  struct {
    uint8_t PMUXE : 4;
    uint8_t PMUXO : 4;
  } bit;
  uint8_t reg;
} PORT_PMUX_Type;
typedef union {
  uint32_t reg;
} PORT_OUT_Type;
typedef struct {
  __IO PORT_OUT_Type DIR, DIRCLR, DIRSET, DIRTGL, OUT, OUTCLR, OUTSET, OUTTGL, IN;
  __IO uint32_t CTRL, WRCONFIG;
  uint8_t Reserved1[4];
  __IO PORT_PMUX_Type PMUX[16];
  __IO PORT_PINCFG_Type PINCFG[32];
  uint8_t Reserved2[32];
} PortGroup;
typedef struct {
  PortGroup Group[2];
} Port;
#define PORT_PINCFG_PMUXEN (0x1u << 0)
#define PORT_PMUX_PMUXE_E_Val 0x4u
#define PORT_PMUX_PMUXO_E_Val 0x4u
#define PORT_PMUX_PMUXE_E (PORT_PMUX_PMUXE_E_Val << 0)
#define PORT_PMUX_PMUXO_E (PORT_PMUX_PMUXO_E_Val << 4)

// ---- GCLK ----
typedef union {
  struct {
    uint8_t : 7;
    uint8_t SYNCBUSY : 1;
  } bit;
  uint8_t reg;
} GCLK_STATUS_Type;
typedef union {
  uint16_t reg;
} GCLK_CLKCTRL_Type;
typedef struct {
  __IO uint8_t CTRL;
  __IO GCLK_STATUS_Type STATUS;
  __IO GCLK_CLKCTRL_Type CLKCTRL;
  __IO uint32_t GENCTRL, GENDIV;
} Gclk;
#define GCLK_CLKCTRL_ID_TCC0_TCC1 (0x1Au)
#define GCLK_CLKCTRL_ID_TCC2_TC3 (0x1Bu)
#define GCLK_CLKCTRL_ID_TC4_TC5 (0x1Cu)
#define GCLK_CLKCTRL_GEN_GCLK0 (0x0u << 8)
#define GCLK_CLKCTRL_CLKEN (0x1u << 14)

// ---- TC (16-bit counter mode) ----
typedef union {
  uint16_t reg;
} TC_CTRLA_Type;
typedef union {
  struct {
    uint8_t : 7;
    uint8_t SYNCBUSY : 1;
  } bit;
  uint8_t reg;
} TC_STATUS_Type;
// INTFLAG is write-one-to-clear on the chip; the stub keeps that (the ISR's overrun check
// depends on it).
struct StubW1C8 {
  uint8_t v;
  void operator=(uint8_t x) volatile { v = static_cast<uint8_t>(v & ~x); }
  operator uint8_t() const volatile { return v; }
};
typedef struct {
  StubW1C8 reg;
} TC_INTFLAG_Type;
typedef union {
  uint16_t reg;
} TC_COUNT16_CC_Type;
typedef union {
  uint16_t reg;
} TC_COUNT16_COUNT_Type;
typedef union {
  uint16_t reg;
} TC_READREQ_Type;
typedef struct {
  __IO TC_CTRLA_Type CTRLA;
  __IO TC_READREQ_Type READREQ;
  __IO uint8_t CTRLBCLR, CTRLBSET, CTRLC, Reserved1, DBGCTRL, Reserved2;
  __IO uint16_t EVCTRL;
  __IO uint8_t INTENCLR;
  __IO union { uint8_t reg; } INTENSET;
  __IO TC_INTFLAG_Type INTFLAG;
  __IO TC_STATUS_Type STATUS;
  __IO TC_COUNT16_COUNT_Type COUNT;
  uint8_t Reserved3[6];
  __IO TC_COUNT16_CC_Type CC[2];
} TcCount16;
typedef union {
  TcCount16 COUNT16;
} Tc;
#define TC_CTRLA_ENABLE (0x1u << 1)
#define TC_CTRLA_MODE_COUNT16 (0x0u << 2)
#define TC_CTRLA_WAVEGEN_MFRQ (0x1u << 5)
#define TC_CTRLA_WAVEGEN_NPWM (0x2u << 5)
#define TC_CTRLA_PRESCALER_DIV1 (0x0u << 8)
#define TC_CTRLA_PRESCALER_DIV16 (0x4u << 8)
#define TC_READREQ_RREQ (0x1u << 15)
#define TC_READREQ_ADDR(value) ((value)&0x1Fu)
#define TC_INTENSET_OVF (0x1u << 0)
#define TC_INTENSET_MC0 (0x1u << 4)
#define TC_INTFLAG_OVF (0x1u << 0)
#define TC_INTFLAG_MC0 (0x1u << 4)

// ---- TCC ----
typedef union {
  uint32_t reg;
} TCC_REG32_Type;
typedef struct {
  __IO TCC_REG32_Type CTRLA;
  __IO uint8_t CTRLBCLR, CTRLBSET;
  uint8_t Reserved1[2];
  __IO TCC_REG32_Type SYNCBUSY;
  __IO uint32_t FCTRLA, FCTRLB, WEXCTRL, DRVCTRL;
  __IO uint16_t Reserved2;
  __IO uint8_t DBGCTRL, Reserved3;
  __IO uint32_t EVCTRL, INTENCLR, INTENSET, INTFLAG, STATUS, COUNT;
  __IO uint16_t PATT, Reserved4;
  __IO TCC_REG32_Type WAVE;
  __IO TCC_REG32_Type PER;
  __IO TCC_REG32_Type CC[4];
  uint8_t Reserved5[16];
  __IO uint16_t PATTB, Reserved6;
  __IO uint32_t WAVEB;
  __IO TCC_REG32_Type PERB;
  __IO TCC_REG32_Type CCB[4];
} Tcc;
#define TCC_CTRLA_ENABLE (0x1u << 1)
#define TCC_CTRLA_PRESCALER_DIV1 (0x0u << 8)
#define TCC_SYNCBUSY_ENABLE (0x1u << 1)
#define TCC_SYNCBUSY_WAVE (0x1u << 6)
#define TCC_SYNCBUSY_PER (0x1u << 7)
#define TCC_WAVE_WAVEGEN_NPWM (0x2u << 0)

// ---- NVMCTRL ----
typedef union {
  uint16_t reg;
} NVMCTRL_CTRLA_Type;
typedef union {
  struct {
    uint32_t : 1;
    uint32_t RWS : 4;
    uint32_t : 2;
    uint32_t MANW : 1;
    uint32_t : 24;
  } bit;
  uint32_t reg;
} NVMCTRL_CTRLB_Type;
typedef union {
  struct {
    uint8_t READY : 1;
    uint8_t ERROR : 1;
    uint8_t : 6;
  } bit;
  uint8_t reg;
} NVMCTRL_INTFLAG_Type;
typedef union {
  uint32_t reg;
} NVMCTRL_ADDR_Type;
typedef struct {
  __IO NVMCTRL_CTRLA_Type CTRLA;
  uint8_t Reserved1[2];
  __IO NVMCTRL_CTRLB_Type CTRLB;
  __IO uint32_t PARAM;
  __IO uint8_t INTENCLR;
  uint8_t Reserved2[3];
  __IO uint8_t INTENSET;
  uint8_t Reserved3[3];
  __IO NVMCTRL_INTFLAG_Type INTFLAG;
  uint8_t Reserved4[3];
  __IO uint16_t STATUS;
  uint8_t Reserved5[2];
  __IO NVMCTRL_ADDR_Type ADDR;
} Nvmctrl;
#define NVMCTRL_CTRLA_CMD_ER (0x02u)
#define NVMCTRL_CTRLA_CMD_WP (0x04u)
#define NVMCTRL_CTRLA_CMD_PBC (0x44u)
#define NVMCTRL_CTRLA_CMDEX_KEY (0xA5u << 8)

extern Port* const PORT;
extern Gclk* const GCLK;
extern Tc* const TC3;
extern Tc* const TC5;
extern Tcc* const TCC0;
extern Tcc* const TCC1;
extern Nvmctrl* const NVMCTRL;

#endif  // FLAPLAB_SAM_STUB_H
