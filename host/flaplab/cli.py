"""The `flaplab` command. Each subcommand is a module in flaplab.commands with

    HELP: str                      one line for `flaplab --help`
    add_arguments(parser) -> None
    run(args) -> int               exit status

Modules are imported only when their command runs, so `flaplab --help` stays fast. Errors the
user can act on (FlaplabError) print as one line, not a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from typing import NoReturn

from flaplab_sim.errors import SimError

from . import __version__
from .errors import FlaplabError

# name -> (module, one-line help). Add a row when you add a command module.
COMMANDS: dict[str, tuple[str, str]] = {
    "train": (
        "flaplab.commands.train",
        "run an experiment (train EXPERIMENT [--rig sil|PORT] [--episodes N] [--seed S] [--run "
        "DIR])",
    ),
    "resume": (
        "flaplab.commands.resume",
        "continue a stopped or killed run (resume DIR [--episodes N])",
    ),
    "plot": (
        "flaplab.commands.plot",
        "plot runs: one run's figures, or several / a sweep overlaid (plot RUN [RUN ...])",
    ),
    "summary": (
        "flaplab.commands.summary",
        "a table of what each run did, and a CSV (summary RUN...|SWEEP [--csv FILE])",
    ),
    "export": (
        "flaplab.commands.export",
        "a run's episodes as Parquet or CSV (export RUN [--out FILE] [--format parquet|csv])",
    ),
    "info": ("flaplab.commands.info", "show a device's HELLO, config and status (info PORT)"),
    "calibrate": (
        "flaplab.commands.calibrate",
        "run, export or import a board's calibration table (calibrate PORT run|export FILE|import "
        "FILE)",
    ),
    "doctor": (
        "flaplab.commands.doctor",
        "bring-up checks of a new board, in order, with what to do (doctor PORT)",
    ),
    "flash": (
        "flaplab.commands.flash",
        "upload the firmware (PlatformIO if installed, else bossac) (flash [--port PORT])",
    ),
    "sil": (
        "flaplab.commands.sil",
        "serve the SIL emulator on a pseudo-terminal (sil [--seed S] [--noise X] [--free|--speed "
        "X])",
    ),
    "identify": (
        "flaplab.commands.identify",
        "fit the rig model to a rig's telemetry (identify PORT --out rig.toml) or check one "
        "(--validate rig.toml)",
    ),
    "rl": (
        "flaplab.commands.rl",
        "chapter 4: train DDPG on the pendulum (rl train --punishment end|step)",
    ),
    "sweep": (
        "flaplab.commands.sweep",
        "a grid of experiments x optimisers x seeds as Ray tasks (sweep EXPERIMENT... --optimisers "
        "ac,cmaes --seeds 5 --set FIELD=V1,V2 [--address ADDR])",
    ),
    "compare": (
        "flaplab.commands.compare",
        "optimisers over seeds on one experiment (compare EXPERIMENT --optimisers "
        "ac,random,cmaes,bo --seeds K --episodes N)",
    ),
}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors in one line (what is wrong, where the help is), exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="flaplab", description="Learn energy-efficient flapping motions on a 2-DoF wing rig."
    )
    parser.add_argument("--version", action="version", version=f"flaplab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_, help_) in COMMANDS.items():
        sub.add_parser(name, help=help_, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--version"]:
        print(f"flaplab {__version__}")
        return 0
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        parser = _parser()
        if argv and argv[0] not in ("-h", "--help"):
            parser.error(f"unknown command {argv[0]!r}")
        parser.print_help()
        return 0 if argv else 2
    name = argv[0]
    module = importlib.import_module(COMMANDS[name][0])
    parser = _Parser(prog=f"flaplab {name}", description=module.HELP)
    module.add_arguments(parser)
    args = parser.parse_args(argv[1:])
    try:
        return int(module.run(args) or 0)
    except (FlaplabError, SimError) as exc:
        print(f"flaplab {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flaplab {name}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (`flaplab info PORT | head`): end quietly, and keep
        # Python from reporting the pipe again when it flushes stdout at exit
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141


if __name__ == "__main__":
    sys.exit(main())
