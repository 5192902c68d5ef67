// SIL board layer: the C ABI of the native shared library `libflaplab_sil.so`.
//
// The library holds the *real* firmware core (firmware/lib/flaplab_core) built for the PC, plus
// this board layer, which plays the part of the Mechaduino: it feeds the core a measured q1,
// takes its q1 effort and q2 command, and moves bytes between the core's serial buffers and
// the host. The plant is not here: it is passed in as a C function pointer (the one plant model
// of sim/, compiled with numba as a cfunc), so every simulation uses the same model.
//
// Time: a simulated clock counted in ticks of the firmware's loop rate. It moves only inside
// sil_run(). Nothing here reads a wall clock. Same inputs and seed -> same outputs, bit for bit.
//
// Per tick, sil_run() does, in this order:
//   1. core tick with the current measured q1 (rad)            -> effort u (counts), q2 cmd (rad)
//   2. plant(ctx, u, q2_cmd, dt, &q1_meas): advance the plant one tick, write the new measurement
//   3. core poll (the Arduino loop() work: parse received bytes, encode replies and telemetry)
//
// Threading: a device is used from one thread at a time. The board layer may use the heap and
// double (it is PC code); the core it wraps may not.
#ifndef FLAPLAB_SIL_API_H
#define FLAPLAB_SIL_API_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

// Advance the plant by dt_s under effort u_counts (driver counts, already saturated by the core)
// and servo command q2_cmd_rad; write the sensor reading of q1 at the end of the step (rad,
// after any quantisation and noise the plant model applies). ctx is the plant's own state.
typedef void (*sil_plant_step_fn)(double* ctx, double u_counts, double q2_cmd_rad, double dt_s,
                                  double* q1_meas_rad);

typedef struct sil_device sil_device;

// What one tick did, for tests, benchmarks and traces (SI units at this boundary).
typedef struct {
  uint64_t tick;       // simulated clock after the tick
  double q1_meas_rad;  // measurement the core saw this tick
  double q1_ref_rad;   // core's q1 reference
  double q2_cmd_rad;   // core's q2 command
  double u_counts;     // core's q1 effort
  uint32_t state;      // core state (protocol enum "state")
  uint32_t faults;     // sticky fault word
} sil_tick_record;

// Create a device with its plant. q1_initial_meas_rad is the first measurement the core sees.
// gravity_gain_counts is this board's default for the config field of that name (the SIL's
// plant-matched value, m*g*r / torque constant, from the plant model); every other config
// default is the core's own. Returns NULL on allocation failure. The device boots as the board
// does: it queues HELLO.
sil_device* sil_create(sil_plant_step_fn plant, double* plant_ctx, double q1_initial_meas_rad,
                       float gravity_gain_counts);
void sil_destroy(sil_device* dev);

// Device reset (power cycle of the board): the core restarts from scratch with its defaults,
// queues HELLO; the plant keeps its physical state. Bytes in flight in both directions are lost.
void sil_reset(sil_device* dev, double q1_meas_rad);

double sil_loop_rate_hz(const sil_device* dev);
uint64_t sil_ticks(const sil_device* dev);

// Host -> device bytes (as if written to the USB port). Returns bytes accepted: what the
// device's receive buffer has room for; the caller keeps the rest and offers it again (as USB
// holds the host back), so the SIL drops no host byte (STATUS rx_bytes_dropped stays 0).
size_t sil_rx(sil_device* dev, const uint8_t* data, size_t n);

// Device -> host bytes waiting; sil_tx copies up to cap of them out and removes them.
size_t sil_tx_pending(const sil_device* dev);
size_t sil_tx(sil_device* dev, uint8_t* buf, size_t cap);

// Run up to max_ticks lockstep ticks. Stops early, after a whole tick, as soon as at least
// tx_threshold bytes are pending (tx_threshold 0: never early). Returns the ticks run.
// If trace is not NULL, it receives one record per tick run (trace_cap records at most).
uint64_t sil_run(sil_device* dev, uint64_t max_ticks, size_t tx_threshold, sil_tick_record* trace,
                 size_t trace_cap);

// Snapshot of the last tick.
void sil_last(const sil_device* dev, sil_tick_record* out);

// The loop() work alone, without a tick: parse received bytes, execute commands, queue their
// replies and pending events. The clock does not move (the board's loop() runs many times
// between two ticks; a command is answered at the device time it arrives).
void sil_poll(sil_device* dev);

// 1 if the device rests with nothing to do: IDLE; HOLD with nothing queued; FAULT once its soft
// stop reached rest or from the tick a level-2 fault cut the effort. A SIL whose clock is not
// the wall's stands still while it rests (SPEC 8.1).
int sil_resting(const sil_device* dev);

// SIL_RESTART (SPEC 8.3): 1 once after the core accepted one (its episode and attempt written
// out), else 0. The core has reset its controller; the caller starts the plant of that key and
// hands its first measurement to sil_restart_plant before the next tick. sil_run returns after
// the tick whose poll accepted one.
int sil_take_restart(sil_device* dev, uint32_t* episode, uint32_t* attempt);
// The address of the byte sil_take_restart tests (nonzero while a SIL_RESTART waits to be taken),
// valid as long as the device: a host that reads it calls sil_take_restart only when one waits.
const uint8_t* sil_restart_flag(const sil_device* dev);
void sil_restart_plant(sil_device* dev, double q1_meas_rad);

// The watchdog_ms of the device's current config.
uint32_t sil_watchdog_ms(const sil_device* dev);

// sil_run, but only while the device is not resting (checked before each tick): returns the
// ticks run (0 if it rests now). Stops as sil_run does on tx_threshold.
uint64_t sil_run_active(sil_device* dev, uint64_t max_ticks, size_t tx_threshold);

// Free bytes in the device's receive buffer (sil_rx accepts at most this many now).
size_t sil_rx_room(const sil_device* dev);

// The firmware's own trajectory validation, for the host's agreement test and its
// out-of-bounds decision. coeffs: a0, a1, b1, ..., per axis, n_coeffs each (<= 17), rad.
// Uses the device's current config limits. Returns 0 if valid, else the NACK code; detail
// outputs may be NULL.
int sil_validate_trajectory(const sil_device* dev, float frequency_hz, const float* q1_coeffs,
                            const float* q2_coeffs, size_t n_coeffs, int16_t* detail_index,
                            float* detail_value);

#ifdef __cplusplus
}
#endif

#endif  // FLAPLAB_SIL_API_H
