// The firmware core: the Controller (tick side) plus the protocol side run from loop().
//
//   Core core(board, info);  core.boot();            // defaults, HELLO queued
//   timer ISR at info.limits.loop_rate_hz:  core.tick();
//   loop():                                 core.poll();
//
// poll() reads the board's serial bytes through the frame decoder, executes each command
// (SPEC §4-§6) and queues its reply, then queues what the tick produced
// (FAULT, EPISODE_RESULT, CALIB_DONE, TELEMETRY) and hands the tx buffer to the board in
// whatever amounts the board takes. Telemetry is encoded only while the tx buffer has room to
// spare for replies; otherwise it stays in the tick's ring, which drops (and counts) the newest
// samples when full, so neither side ever blocks. Replies and results are never dropped here.
//
// Duplicates (SPEC 5): the seq and CRC of the last executed command and its reply are kept; the
// same frame again, any command's and a query's too, is not executed: the cached reply is
// re-sent as a new frame with its duplicate marker set (flags bit0 of ACK, PONG, CONFIG,
// STATUS, EPISODE_RESULT, CALIB_DATA; bit1 of HELLO's, bit2 of DIAG's), so a re-sent STATUS or
// PONG says that its values are of the first try. A re-sent NACK is the same refusal, unmarked.
// Back-pressure (poll): commands are read only while their replies fit the tx buffer, the boot
// HELLO goes first, so every command gets exactly one reply and none is dropped (STATUS counts
// replies_dropped, which stays 0, and rx_held_polls, the polls that deferred reading).
#ifndef FLAPLAB_CORE_H
#define FLAPLAB_CORE_H

#include <stddef.h>
#include <stdint.h>

#include "board.h"
#include "config.h"
#include "controller.h"
#include "protocol/protocol.h"
#include "validate.h"

namespace flaplab {

constexpr uint8_t kFwMajor = 0, kFwMinor = 1, kFwPatch = 0;
constexpr float kFreqMinHz = 0.1f;
constexpr float kFreqMaxHz = 5.0f;
constexpr size_t kTxBufferBytes = 1536;
constexpr size_t kTelemetryReserveBytes = 512;  // tx room kept free for replies
// Any device frame on the wire (a reply of any type fits), and the smallest host frame that gets
// a reply (8 bytes before COBS -> 9 encoded + the delimiter): poll()'s back-pressure.
constexpr size_t kReplyWireMax = protocol::wire_bytes_max(protocol::MAX_PAYLOAD);
constexpr size_t kMinReplyFrameWire = 10;
static_assert(kTxBufferBytes >= kTelemetryReserveBytes + kReplyWireMax, "room for a reply");
constexpr size_t kCalibBlobMaxBytes = 1024;

// The device state and latched faults, as a board shows them (an LED).
struct DeviceStatus {
  uint8_t state;    // protocol enum state
  uint32_t faults;  // the sticky fault word
};

struct DeviceInfo {
  uint8_t device_kind;        // protocol enum device_kind
  BoardLimits limits;         // loop rate (the board's true timer rate) and hard limits
  float gravity_gain_counts;  // this board's default for that config field
};

class Core {
 public:
  Core(Board& board, const DeviceInfo& info);

  // Power-on: default config, everything cleared, HELLO queued.
  void boot();
  void tick() { ctl_.tick(); }
  void poll();
  // Tick context, after tick(): the board found this tick late (its timer had already fired
  // again); counted, and LOOP_OVERRUN latched at the next tick.
  void note_loop_overrun() { ctl_.note_loop_overrun(); }
  // Loop context: state and faults, read under the board lock.
  DeviceStatus status() const;

  // The board's defaults (Config{} with this board's gravity gain).
  Config default_config() const;
  TrajectoryLimits trajectory_limits() const;
  Controller& controller() { return ctl_; }
  const Controller& controller() const { return ctl_; }
  const protocol::DecoderCounters& rx_counters() const { return dec_.counters(); }
  uint32_t tx_frames() const { return tx_frames_; }
  // polls that left host bytes unread because replies filled the tx buffer (back-pressure)
  uint32_t rx_held_polls() const { return rx_held_polls_; }
  // replies that did not fit the tx buffer (back-pressure keeps this 0)
  uint32_t replies_dropped() const { return replies_dropped_; }
  uint32_t uptime_ms() const;

 private:
  struct Lock {
    explicit Lock(Board& b) : b_(b) { b_.lock(); }
    ~Lock() { b_.unlock(); }
    Board& b_;
  };

  void handle_frame(const protocol::FrameView& f);
  // Runs one command: keeps its seq and type for the reply, hands the decoded payload to its
  // handler below, which queues exactly one reply (reply, reply_ack, reply_nack).
  void execute(const protocol::FrameView& f);
  void on_ping(const protocol::Ping& m);
  void on_set_config(const protocol::SetConfig& m);
  void on_load_trajectory(const protocol::LoadTrajectory& m);
  void on_clear_faults(const protocol::ClearFaults& m);
  void on_get_status();
  void on_get_diag();
  void on_open_loop_step(const protocol::OpenLoopStep& m);
  void on_get_result(const protocol::GetResult& m);
  void on_calib_read(const protocol::CalibRead& m);
  void on_calib_write(const protocol::CalibWrite& m);
  // SIL_RESTART: a board that can start again keyed (the SIL) does so at rest (SPEC 8.3).
  void on_sil_restart(const protocol::SilRestart& m);
  // The cached reply again, marked duplicate (a retried command frame).
  void resend_duplicate();
  // A Controller command run under the board lock; a result it ended (STOP, ESTOP) is copied
  // after the lock and published under it again (Controller::result_deferred).
  CommandReply locked(CommandReply (Controller::*command)());
  // Result number n (posted) copied outside the lock; false: it was dropped meanwhile (the copy
  // is then not to be used).
  bool copy_posted_result(uint32_t n, EpisodeResult* out) const;
  uint8_t locked_state() const;
  // NO_CALIBRATION latched while the board has no valid table / cleared once it has one
  // (caller holds the lock).
  void latch_missing_calibration();
  void clear_no_calibration();
  void send_pending_events();
  void flush();
  size_t tx_free() const { return kTxBufferBytes - tx_len_; }

  // Queue a device frame (new seq). Returns false (nothing queued) if it does not fit.
  bool queue_payload(protocol::MsgType type, const uint8_t* payload, size_t len);
  template <class M>
  bool queue(const M& m) {
    uint8_t p[M::MAX_BYTES > 0 ? M::MAX_BYTES : 1] = {};
    size_t len = 0;
    if (!protocol::pack(m, p, sizeof p, len)) return false;
    return queue_payload(M::TYPE, p, len);
  }
  // A reply to the command being executed: queued and kept for duplicates.
  template <class M>
  void reply(const M& m) {
    size_t len = 0;
    if (!protocol::pack(m, reply_payload_, sizeof reply_payload_, len)) return;
    reply_type_ = M::TYPE;
    reply_len_ = len;
    if (!queue_payload(reply_type_, reply_payload_, reply_len_)) ++replies_dropped_;
  }
  // Replies to the command being executed (cmd_seq_, cmd_type_).
  void reply_ack(bool duplicate);
  void reply_nack(uint8_t code, int16_t index = -1, float value = 0.0f);
  void reply_command(const CommandReply& r);
  protocol::Hello make_hello(uint16_t re_seq) const;
  protocol::EpisodeResult to_wire(const EpisodeResult& r, uint16_t re_seq) const;

  Board& board_;
  DeviceInfo info_;
  Controller ctl_;
  protocol::FrameDecoder dec_;

  uint8_t tx_[kTxBufferBytes];
  size_t tx_len_ = 0;
  uint16_t tx_seq_ = 0;
  uint32_t tx_frames_ = 0;
  uint32_t rx_held_polls_ = 0;
  uint32_t replies_dropped_ = 0;

  bool hello_pending_ = false;
  uint32_t results_sent_ = 0;
  uint32_t faults_to_send_ = 0;
  int32_t fault_detail_q16_ = 0;
  bool calib_done_to_send_ = false;
  CalibOutcome calib_done_{};

  uint16_t cmd_seq_ = 0;  // the command being executed
  uint8_t cmd_type_ = 0;
  bool have_last_ = false;
  uint16_t last_seq_ = 0;
  uint32_t last_crc_ = 0;
  protocol::MsgType reply_type_ = protocol::MsgType::ACK;
  uint8_t reply_payload_[protocol::MAX_PAYLOAD];
  size_t reply_len_ = 0;

  uint8_t calib_blob_[kCalibBlobMaxBytes];
  uint16_t calib_next_chunk_ = 0;
  uint16_t calib_chunks_ = 0;

  uint64_t rate_mhz_;  // loop rate in mHz
};

}  // namespace flaplab

#endif  // FLAPLAB_CORE_H
