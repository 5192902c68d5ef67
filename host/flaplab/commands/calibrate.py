"""flaplab calibrate PORT run|export FILE|import FILE: the board's encoder calibration table."""

from __future__ import annotations

import argparse

from ..calibration import (
    export_table,
    import_table,
    read_blob_file,
    run_calibration,
    write_blob_file,
)
from ..errors import FlaplabError
from ..link import Link

HELP = (
    "run, export or import a board's calibration table (survives firmware uploads only if exported)"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("port", help="the board's serial port (e.g. /dev/ttyACM0) or a pyserial URL")
    p.add_argument(
        "action",
        choices=("run", "export", "import"),
        help="run: step through every full step and store a new table; export FILE: save the "
        "board's table; import FILE: send a saved table to the board",
    )
    p.add_argument("file", nargs="?", help="the table file (export/import)")
    p.add_argument(
        "--timeout", type=float, default=120.0, help="seconds to wait for CALIB_DONE (run)"
    )


def run(args: argparse.Namespace) -> int:
    if args.action in ("export", "import") and not args.file:
        raise FlaplabError(f"calibrate {args.action} needs a FILE")
    if args.action == "import":
        blob = read_blob_file(args.file)  # read before opening the port: a bad path changes nothing
    with Link.open(args.port) as link:
        if args.action == "run":
            print(
                f"calibrating on {args.port}: the motor steps once round (about 30 s); keep the "
                "wing free",
                flush=True,
            )
            done = run_calibration(link, timeout_s=args.timeout)
            print(
                f"calibrated {done.steps} steps on {args.port}; worst step deviation "
                f"{done.detail_value:.4g} rad"
            )
            print(
                f"save it (uploads erase it): flaplab calibrate {args.port} export mechaduino.flcb"
            )
        elif args.action == "export":
            blob = export_table(link)
            write_blob_file(args.file, blob)
            print(f"wrote {len(blob)} bytes of calibration table to {args.file}")
        else:
            table = import_table(link, blob)
            print(f"stored the {table.steps_per_rev}-step table from {args.file} on {args.port}")
    return 0
