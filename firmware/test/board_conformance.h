// What every flaplab::Board backend must do (board.h, tick_io.h, byte_channel.h,
// calibrator.h), as checks a backend's own test runs on it: the fake board and the SIL board in
// test_core.cpp, the Mechaduino board (against the Arduino stub) in stub_main.cpp.
//
//   - serial_write takes at most what it is given, serial_read copies at most cap;
//   - with nothing moving, two read_q1 give the same angle and the same frame verdict;
//   - an effort of 0 cuts the drive (the probe reads what the backend applies);
//   - a board without a calibrator says so (nullptr); one with a calibrator imports a valid blob
//     (-1), then says the table is valid and exports exactly that blob, refuses to read past its
//     end, refuses a corrupted blob with its rule (4: crc) and keeps the stored one, and a run
//     that is begun and aborted leaves the drive cut.
#ifndef FLAPLAB_BOARD_CONFORMANCE_H
#define FLAPLAB_BOARD_CONFORMANCE_H

#include <stdint.h>
#include <string.h>

#include "board.h"

namespace flaplab_test {

struct ConformanceProbe {
  // The drive magnitude the backend applies now (its own units, 0 = no current).
  int32_t (*drive)(void* ctx);
  void* ctx;
  // For a board with a calibrator: a valid table blob for it.
  const uint8_t* valid_blob;
  uint16_t valid_blob_len;
};

// check(ok, what) records one named check.
template <class Check>
void check_board_conforms(flaplab::Board& b, const ConformanceProbe& p, Check check) {
  uint8_t buf[700] = {};
  bool at_most = true;
  for (size_t n : {size_t{0}, size_t{1}, size_t{63}, size_t{64}, size_t{65}, sizeof buf}) {
    at_most = at_most && b.serial_write(buf, n) <= n;
  }
  check(at_most, "conformance: serial_write takes at most what it is given");
  check(b.serial_read(buf, 0) == 0 && b.serial_read(buf, 3) <= 3,
        "conformance: serial_read copies at most cap");

  int32_t q_a = 0, q_b = 1;
  const bool ok_a = b.read_q1(&q_a);
  const bool ok_b = b.read_q1(&q_b);
  check(q_a == q_b && ok_a == ok_b, "conformance: two read_q1 with nothing moving agree");

  b.write_q1_effort(50 << 8);
  b.write_q1_effort(0);
  b.write_q2_angle(0);
  check(p.drive(p.ctx) == 0, "conformance: an effort of 0 cuts the drive");

  b.lock();
  b.unlock();

  flaplab::Calibrator* cal = b.calibrator();
  const flaplab::Board& cb = b;
  check((cal == nullptr) == (cb.calibrator() == nullptr),
        "conformance: calibrator() answers the same through a const board");
  if (cal == nullptr) return;
  check(p.valid_blob != nullptr,
        "conformance: the test gives a blob for a board with a calibrator");
  if (p.valid_blob == nullptr) return;
  const uint16_t n = p.valid_blob_len;
  check(cal->calib_blob_write(p.valid_blob, n) == -1 && cal->calibration_valid(),
        "conformance: a valid blob is imported and the table is valid");
  uint8_t back[1024] = {};
  const bool read_ok = n <= sizeof back && cal->calib_blob_size() == n &&
                       cal->calib_blob_read(back, 0, n) && memcmp(back, p.valid_blob, n) == 0;
  check(read_ok, "conformance: the export is exactly the imported blob");
  check(!cal->calib_blob_read(back, n, 1), "conformance: no read past the blob's end");
  uint8_t bad[1024];
  memcpy(bad, p.valid_blob, n);
  bad[n - 1] ^= 0x01;  // a point changed: the CRC no longer matches
  check(cal->calib_blob_write(bad, n) == 4,
        "conformance: a corrupted blob is refused (rule 4, crc)");
  check(cal->calib_blob_read(back, 0, n) && memcmp(back, p.valid_blob, n) == 0,
        "conformance: the refused import left the stored blob");
  if (!cal->calib_run_supported()) {  // a table keeper (the SIL): it refuses to begin a run
    b.lock();
    const bool began = cal->calib_begin();
    b.unlock();
    check(!began, "conformance: a calibrator without runs refuses calib_begin");
    return;
  }
  b.lock();
  const bool began = cal->calib_begin();
  b.unlock();
  cal->calib_abort();
  check(began && p.drive(p.ctx) == 0, "conformance: a run begun and aborted leaves the drive cut");
}

}  // namespace flaplab_test

#endif  // FLAPLAB_BOARD_CONFORMANCE_H
