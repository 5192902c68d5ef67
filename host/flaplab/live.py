"""A run as it happens, in TensorBoard: `flaplab train ... --tensorboard` (and `resume`).

    with TensorBoardFollower(run_dir, image_every=25):
        start_run(...)                 # or anything else that appends to the run

A follower reads the run's episodes.jsonl as the run appends to it (complete lines only: the
file is the run's commit point, so the follower can never see an episode the run did not
record, and it changes nothing in the run) and writes TensorBoard events into
<run>/tensorboard/. `tensorboard --logdir runs` then shows every followed run, live:

  episode/reward              the episode's reward (punishments included)
  episode/best_so_far         the best reward so far
  episode/mean_amplitude_deg  the action's mean |coefficient| (report fig. 5.10)
  episode/out_of_bounds       1 for an out-of-bounds (never run) episode
  faults/<KIND>               the count so far of faulted episodes by fault kind
  trajectory (image)          every `image_every` episodes and at each new best: the q1 and q2
                              references over one period and, where recorded, the measured q1
  fault (text)                the fault kinds of each faulted episode

Writing goes through torch.utils.tensorboard (the tensorboard package's event format).
"""

from __future__ import annotations

import contextlib
import json
import math
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from .action import Trajectory
from .errors import FlaplabError
from .runs import EPISODES, RunDir

TENSORBOARD_DIR = "tensorboard"


class TensorBoardFollower:
    """Follow one run directory into <run>/tensorboard/ (see the module docstring)."""

    def __init__(self, run_dir: Path | str, image_every: int = 25, poll_s: float = 0.5):
        self.run_dir = Path(run_dir)
        self.image_every = max(1, int(image_every))
        self.poll_s = poll_s
        self._writer = None  # made once the run exists (RunDir.create wants an empty directory)
        self._offset = 0
        self._pending = b""
        self._best = -math.inf
        self._faults: Counter = Counter()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.logged = 0

    @property
    def writer(self):
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter  # noqa: PLC0415 (heavy)

            self._writer = SummaryWriter(log_dir=str(self.run_dir / TENSORBOARD_DIR))
        return self._writer

    # ---- reading
    def poll(self) -> int:
        """Log the episodes appended since the last poll; how many."""
        path = self.run_dir / EPISODES
        if not path.exists():  # the run is not created yet
            return 0
        try:
            with open(path, "rb") as f:
                f.seek(self._offset)
                data = f.read()
        except FileNotFoundError:
            return 0
        self._offset += len(data)
        lines = (self._pending + data).split(b"\n")
        self._pending = lines.pop()  # a line still being written: next time
        n = 0
        for line in lines:
            if line.strip():
                self.episode(json.loads(line))
                n += 1
        if n:
            self.writer.flush()
        return n

    # ---- writing
    def episode(self, rec: dict[str, Any]) -> None:
        e = int(rec["episode"])
        reward = float(rec["reward"])
        new_best = reward > self._best
        self._best = max(self._best, reward)
        w = self.writer
        w.add_scalar("episode/reward", reward, e)
        w.add_scalar("episode/best_so_far", self._best, e)
        if rec.get("mean_amplitude_deg") is not None:
            w.add_scalar("episode/mean_amplitude_deg", float(rec["mean_amplitude_deg"]), e)
        w.add_scalar("episode/out_of_bounds", float(bool(rec.get("out_of_bounds"))), e)
        faults = rec.get("fault")
        if faults:
            kinds = [faults] if isinstance(faults, str) else list(faults)
            for kind in kinds:
                self._faults[kind] += 1
                w.add_scalar(f"faults/{kind}", self._faults[kind], e)
            w.add_text("fault", f"episode {e}: {', '.join(kinds)}", e)
        if (e + 1) % self.image_every == 0 or (new_best and e > 0):
            self._trajectory(rec, e)
        self.logged += 1

    def _trajectory(self, rec: dict[str, Any], e: int) -> None:
        if rec.get("q1_coeffs_rad") is None:
            return
        import matplotlib  # noqa: PLC0415 (heavy; loaded only when used)

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415

        traj = Trajectory(
            rec["frequency_hz"], np.asarray(rec["q1_coeffs_rad"]), np.asarray(rec["q2_coeffs_rad"])
        )
        t = np.linspace(0.0, traj.period_s, 400)
        q = np.degrees(traj.evaluate(t))
        fig, ax = plt.subplots(figsize=(6, 3.2))
        ax.plot(t, q[0], color="C1", label="q1 reference")
        ax.plot(t, q[1], color="C5", label="q2 reference")
        rel = rec.get("telemetry")
        if rel and (self.run_dir / rel).is_file():
            with np.load(self.run_dir / rel) as tel:
                rate = float((rec.get("result") or {}).get("loop_rate_hz") or 6500.0)
                ts = tel["sample_index"] / rate
                ax.plot(ts, np.degrees(tel["q1_rad"]), ".", ms=2, color="C0", label="q1 measured")
        what = "out of bounds, not run" if rec.get("out_of_bounds") else f"{rec['reward']:.4g}"
        ax.set_title(f"episode {e}: reward {what}", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("angle [deg]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=3)
        fig.tight_layout()
        self.writer.add_figure("trajectory", fig, e, close=True)
        plt.close(fig)

    # ---- following in the background
    def _follow(self) -> None:
        while not self._stop.wait(self.poll_s):
            self.poll()

    def __enter__(self) -> TensorBoardFollower:
        self._offset = 0
        if (self.run_dir / EPISODES).exists():  # a resumed run: its earlier episodes were
            run, partial = RunDir.open(self.run_dir)  # logged when they ran; the counts here
            for rec in run.episodes:
                self._best = max(self._best, float(rec["reward"]))
                faults = rec.get("fault") or ()
                self._faults.update([faults] if isinstance(faults, str) else faults)
            self._offset = (self.run_dir / EPISODES).stat().st_size - len(partial)
        self._thread = threading.Thread(target=self._follow, name="tensorboard", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.poll()
        if self._writer is not None:
            self._writer.close()


def add_arguments(p) -> None:
    """--tensorboard and --tensorboard-every for `flaplab train` and `flaplab resume`."""
    p.add_argument(
        "--tensorboard",
        action="store_true",
        help="log each episode live into RUN/tensorboard/ (tensorboard --logdir runs)",
    )
    p.add_argument(
        "--tensorboard-every",
        type=int,
        default=25,
        metavar="N",
        help="with --tensorboard: the trajectory as an image every N episodes (and at each new "
        "best; default %(default)s)",
    )


def following(run_dir: Path | str, args) -> contextlib.AbstractContextManager:
    """A TensorBoardFollower of run_dir when args.tensorboard, else a context doing nothing."""
    if not getattr(args, "tensorboard", False):
        return contextlib.nullcontext()
    if args.tensorboard_every < 1:
        raise FlaplabError("--tensorboard-every must be >= 1")
    return TensorBoardFollower(run_dir, image_every=args.tensorboard_every)
