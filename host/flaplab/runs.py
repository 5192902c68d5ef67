"""Run directories: everything a run produced, written so that nothing is ever lost.

    <run>/config.json      what was run: {"kind": "fourier", "experiment": {...}, "seed", "budget",
                           "rig": URL or "shape", "created"}; written once, never changed
    <run>/versions.json    git commit (+ dirty flag), protocol schema hash, flaplab and python
                           versions, the version of every library the results depend on
                           ("libraries": numpy, scipy, numba, torch, cma, botorch, gpytorch,
                           gymnasium, stable-baselines3, ...), and per session (appended:
                           {"sessions": [...]}) the device HELLO and config and the libraries
                           that session ran with
    <run>/requirements.lock  the whole environment the run was made with, `name==version` a line
                           (`pip install -c requirements.lock ...` rebuilds it)
    <run>/episodes.jsonl   one JSON object per episode, in order, episode counting from 0;
                           appended, flushed and fsync'ed as each episode ends
    <run>/telemetry/NNNNNN.npz   the episode's decimated telemetry (written before its line)
    <run>/checkpoint.pt    the optimiser's state_dict after `episodes` tells, pickled (atomic
                           replace)
    <run>/state.json       {"target_episodes", "completed"} (atomic replace)
    <run>/plots/           written by `flaplab plot`

A line of episodes.jsonl is the commit point of an episode: an episode is recorded exactly when
its complete line is on disk. A run killed at any moment leaves at most one partial last line
(detected: it does not parse or lacks its newline) and maybe a telemetry file of that episode;
on resume the partial line is cut off with a message and the episode runs again, its telemetry
file overwritten. Anything else that does not parse or does not count 0, 1, 2, ... is a corrupt
run directory: `RunDir.open` raises FlaplabError and changes nothing.

Other run kinds (the RL engineer's chapter-4 runs) share config.json with another "kind" and
their own files; `flaplab plot` dispatches on it.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import io
import json
import math
import os
import pickle
import platform
import subprocess
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__, protocol
from .errors import FlaplabError
from .paths import checkout_root

CONFIG = "config.json"
VERSIONS = "versions.json"
EPISODES = "episodes.jsonl"
CHECKPOINT = "checkpoint.pt"
STATE = "state.json"
LOCK = "requirements.lock"
TELEMETRY = "telemetry"

#: Keys every episode line has.
REQUIRED_KEYS = ("episode", "action", "reward")


# ------------------------------------------------------------------------------------------------
# atomic file helpers


#: what may differ between two runs of the same actions on the same device: when it ran, what
#: the link took to deliver it, and the device's id for it (a rerun gets a new one) and how much
#: telemetry reached the host. Everything else of an episode record is its outcome.
CIRCUMSTANCE_KEYS = ("timing", "recovery")
CIRCUMSTANCE_RESULT_KEYS = ("device_episode_id", "telemetry_received", "recovered_by_get_result")


def outcome_fields(record: dict[str, Any]) -> dict[str, Any]:
    """An episode record without its circumstances (CIRCUMSTANCE_KEYS): two runs of the same
    actions on the same device must agree on this, whatever their links did."""
    out = {k: v for k, v in record.items() if k not in CIRCUMSTANCE_KEYS}
    if isinstance(out.get("result"), dict):
        out["result"] = {
            k: v for k, v in out["result"].items() if k not in CIRCUMSTANCE_RESULT_KEYS
        }
    return out


def fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write data to path so that path holds either its old content or all of data."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_dir(path.parent)


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, default=_json_default) + "\n").encode())


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, bytes):
        return o.hex()
    if hasattr(o, "__dataclass_fields__"):
        return dataclasses.asdict(o)
    if hasattr(o, "name") and hasattr(o, "value"):  # enums
        return o.name
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def _finite_json(obj: Any) -> Any:
    """Replace NaN/inf by None so every line is strict JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_json(v) for v in obj]
    return obj


# ------------------------------------------------------------------------------------------------
# versions


def git_version(root: Path) -> dict[str, Any]:
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5
        )
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
        )
        if commit.returncode != 0:
            return {"git_commit": None, "git_dirty": None}
        return {"git_commit": commit.stdout.strip(), "git_dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        return {"git_commit": None, "git_dirty": None}


#: The libraries a run's results depend on (versions.json names each; the run's
#: requirements.lock pins the whole environment).
RESULT_LIBRARIES = (
    "numpy",
    "scipy",
    "numba",
    "torch",
    "cma",
    "botorch",
    "gpytorch",
    "gymnasium",
    "stable-baselines3",
    "pyserial",
    "cobs",
    "matplotlib",
    "ray",
    "pyarrow",
    "tqdm",
)


def library_versions() -> dict[str, str | None]:
    """The installed version of each of RESULT_LIBRARIES (None: not installed)."""
    out: dict[str, str | None] = {}
    for name in RESULT_LIBRARIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


def environment_lock() -> str:
    """Every distribution of this environment as `name==version`, one a line, sorted: the text of
    a run's requirements.lock (and of the project's, `make lock`). flaplab itself is left out
    (its git commit is in versions.json)."""
    pins: dict[str, str] = {}
    for dist in importlib.metadata.distributions():
        name = dist.metadata["Name"]
        if not name or name.lower() == "flaplab":
            continue
        pins.setdefault(name.lower().replace("_", "-"), f"{name}=={dist.version}")
    lines = [pins[k] for k in sorted(pins)]
    head = f"# python {platform.python_version()}; pip install -c requirements.lock ...\n"
    return head + "\n".join(lines) + "\n"


def lock_differences(lock_text: str) -> list[str]:
    """'name recorded -> now' for each pinned distribution whose installed version differs."""
    now = {}
    for line in environment_lock().splitlines():
        if "==" in line and not line.startswith("#"):
            name, version = line.split("==", 1)
            now[name.lower().replace("_", "-")] = version
    out = []
    for line in lock_text.splitlines():
        if "==" not in line or line.startswith("#"):
            continue
        name, version = line.split("==", 1)
        current = now.get(name.lower().replace("_", "-"))
        if current != version:
            out.append(f"{name} {version} -> {current or 'not installed'}")
    return out


def software_versions() -> dict[str, Any]:

    out: dict[str, Any] = {
        "flaplab": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    root = checkout_root()
    out.update(git_version(root) if root is not None else {"git_commit": None, "git_dirty": None})
    try:
        out["protocol_version"] = protocol.PROTOCOL_VERSION
        out["schema_hash"] = f"0x{protocol.SCHEMA_HASH:08X}"
    except Exception as exc:  # the codec is another area's; a run without it still records why
        out["schema_hash"] = None
        out["schema_error"] = f"{type(exc).__name__}: {exc}"
    out["libraries"] = library_versions()
    out["torch"] = out["libraries"]["torch"]
    return out


# ------------------------------------------------------------------------------------------------


@dataclass
class LoadedEpisodes:
    records: list[dict[str, Any]]
    truncated_tail: bytes  # the partial last line (b"" if none)
    good_bytes: int  # length of the file up to the end of the last complete line


def read_episodes(path: Path) -> LoadedEpisodes:
    """Parse episodes.jsonl strictly. A partial *last* line is reported, not an error; any other
    bad line, or episodes not counting 0, 1, 2, ..., is FlaplabError."""
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        return LoadedEpisodes([], b"", 0)
    records: list[dict[str, Any]] = []
    pos = 0
    lines = data.split(b"\n")
    tail = b""
    for i, line in enumerate(lines):
        last = i == len(lines) - 1
        if last:
            tail = line  # after the final newline: b"" for a clean file
            break
        where = f"{path}: line {i + 1}"
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            raise FlaplabError(
                f"{where} is not valid JSON: the run directory is corrupt (not a cut-off last line)"
            ) from None
        if not isinstance(rec, dict) or any(k not in rec for k in REQUIRED_KEYS):
            raise FlaplabError(
                f"{where} is not an episode record (needs {', '.join(REQUIRED_KEYS)})"
            )
        if rec["episode"] != len(records):
            raise FlaplabError(
                f"{where} holds episode {rec['episode']!r}, expected {len(records)}: the run "
                "directory is corrupt"
            )
        records.append(rec)
        pos += len(line) + 1
    # a tail is a partial write even if it parses: the newline is the line's last byte written
    return LoadedEpisodes(records, tail, pos)


class RunDir:
    """One run directory (see the module docstring). Create with `RunDir.create`, reopen with
    `RunDir.open` (validates everything, changes nothing)."""

    def __init__(
        self,
        path: Path,
        config: dict[str, Any],
        episodes: list[dict[str, Any]],
        state: dict[str, Any],
    ):
        self.path = Path(path)
        self.config = config
        self.episodes = episodes
        self.state = state
        self._fh: io.BufferedWriter | None = None
        self._good_bytes = (
            (self.path / EPISODES).stat().st_size if (self.path / EPISODES).exists() else 0
        )

    # ---- construction
    @classmethod
    def create(cls, path: Path, config: dict[str, Any], target_episodes: int) -> RunDir:
        path = Path(path)
        if path.exists() and any(path.iterdir()):
            raise FlaplabError(
                f"run directory {path} already exists and is not empty; use `flaplab resume "
                f"{path}` or another --run"
            )
        path.mkdir(parents=True, exist_ok=True)
        (path / TELEMETRY).mkdir(exist_ok=True)
        config = dict(config)
        config.setdefault("created", time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        atomic_write_json(path / CONFIG, config)
        atomic_write_json(path / VERSIONS, {"software": software_versions(), "sessions": []})
        atomic_write_bytes(path / LOCK, environment_lock().encode())
        state = {"target_episodes": int(target_episodes), "completed": False}
        atomic_write_json(path / STATE, state)
        (path / EPISODES).touch()
        fsync_dir(path)
        return cls(path, config, [], state)

    @classmethod
    def open(cls, path: Path) -> tuple[RunDir, bytes]:
        """(run, partial_last_line). Raises FlaplabError for anything but a cut-off last line."""
        path = Path(path)
        if not path.is_dir():
            raise FlaplabError(f"no run directory at {path}")
        config = _read_json(path / CONFIG, "config")
        state = _read_json(path / STATE, "state")
        if not isinstance(state.get("target_episodes"), int):
            raise FlaplabError(
                f"{path / STATE} has no integer target_episodes: the run directory is corrupt"
            )
        loaded = read_episodes(path / EPISODES)
        run = cls(path, config, loaded.records, state)
        run._good_bytes = loaded.good_bytes
        return run, loaded.truncated_tail

    @property
    def kind(self) -> str:
        return self.config.get("kind", "fourier")

    def cut_partial_line(self) -> None:
        """Drop a partial last line of episodes.jsonl (after `open` reported it)."""
        p = self.path / EPISODES
        with open(p, "r+b") as f:
            f.truncate(self._good_bytes)
            f.flush()
            os.fsync(f.fileno())

    # ---- episodes
    def append_episode(
        self,
        record: dict[str, Any],
        telemetry: dict[str, np.ndarray] | None = None,
        sync: bool = True,
    ) -> None:
        """Record one episode: its telemetry file first, then its line (the commit point),
        flushed and fsync'ed before returning. sync=False: flushed only (a process that dies
        keeps it; the next sync() makes it durable), for episodes that are cheap to run again
        (the twin's: flaplab.twin)."""
        e = len(self.episodes)
        if record.get("episode") != e:
            raise FlaplabError(f"episode record {record.get('episode')!r} appended as episode {e}")
        if telemetry:
            rel = f"{TELEMETRY}/{e:06d}.npz"
            buf = io.BytesIO()
            np.savez_compressed(buf, allow_pickle=False, **telemetry)
            (self.path / TELEMETRY).mkdir(exist_ok=True)
            atomic_write_bytes(self.path / rel, buf.getvalue())
            record = {**record, "telemetry": rel}
        line = (
            json.dumps(
                _finite_json(record), default=_json_default, allow_nan=False, separators=(",", ":")
            )
            + "\n"
        )
        if self._fh is None:
            self._fh = open(self.path / EPISODES, "ab")
        self._fh.write(line.encode())
        self._fh.flush()
        if sync:
            os.fsync(self._fh.fileno())
        self.episodes.append(json.loads(line))

    def telemetry(self, episode: int) -> dict[str, np.ndarray] | None:
        rel = self.episodes[episode].get("telemetry")
        if not rel:
            return None
        with np.load(self.path / rel) as z:
            return {k: z[k] for k in z.files}

    # ---- checkpoints
    def save_checkpoint(self, episodes: int, optimiser_state: dict[str, Any]) -> None:
        """Pickled (torch tensors pickle too), so optimisers without torch never import it."""
        data = pickle.dumps(
            {"format": 1, "episodes": int(episodes), "optimiser": optimiser_state},
            protocol=pickle.HIGHEST_PROTOCOL,
        )
        atomic_write_bytes(self.path / CHECKPOINT, data)

    def load_checkpoint(self) -> tuple[int, dict[str, Any] | None]:
        """(episodes covered, optimiser state) or (0, None) without a checkpoint."""
        p = self.path / CHECKPOINT
        if not p.exists():
            return 0, None
        try:
            with open(p, "rb") as f:
                ck = pickle.load(f)
            n = int(ck["episodes"])
            state = ck["optimiser"]
        except Exception as exc:
            raise FlaplabError(
                f"{p} is unreadable ({type(exc).__name__}): the run directory is corrupt"
            ) from None
        if n > len(self.episodes):
            raise FlaplabError(
                f"{p} covers {n} episodes but {self.path / EPISODES} holds {len(self.episodes)}: "
                "the run directory is corrupt"
            )
        return n, state

    # ---- state / versions
    def set_state(self, **changes) -> None:
        self.state = {**self.state, **changes}
        atomic_write_json(self.path / STATE, self.state)

    def add_session(self, session: dict[str, Any]) -> None:
        p = self.path / VERSIONS
        v: dict[str, Any] = (
            _read_json(p, "versions")
            if p.exists()
            else {"software": software_versions(), "sessions": []}
        )
        v.setdefault("sessions", []).append({**session, "libraries": library_versions()})
        atomic_write_json(p, v)

    def sync(self) -> None:
        """Make every episode appended so far durable (fsync; see append_episode's sync)."""
        if self._fh is not None:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        if self._fh is not None:
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None

    # ---- summaries
    def rewards(self) -> np.ndarray:
        return np.array([r["reward"] for r in self.episodes], dtype=np.float64)

    def actions(self) -> Iterable[np.ndarray]:
        return (np.asarray(r["action"], dtype=np.float64) for r in self.episodes)


def _read_json(path: Path, what: str) -> dict[str, Any]:
    try:
        obj = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise FlaplabError(
            f"{path} is missing: not a flaplab run directory (or a corrupt one)"
        ) from None
    except (json.JSONDecodeError, UnicodeDecodeError):
        raise FlaplabError(f"{path} is not valid JSON: the run directory is corrupt") from None
    if not isinstance(obj, dict):
        raise FlaplabError(f"{path} does not hold a {what} object: the run directory is corrupt")
    return obj
