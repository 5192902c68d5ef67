"""Experiments as files: one typed, seeded, named config per experiment of the report.

An experiment file (flaplab/experiment_files/<name>.py, shipped with the package, or any path)
defines

    EXPERIMENT = Experiment(name=..., source="table 5.2", action=ActionSpace(...), reward=...,
                            punishment=..., optimiser="ac", optimiser_config=ActorCriticConfig(...),
                            episodes=..., seed=..., rig="sil", ...)

and reads top to bottom: every setting of the run is in that one object. `load_experiment(name)`
imports it; `Experiment.to_dict()` / `Experiment.from_dict()` store it in a run directory's
config.json, so a run resumes from its own copy even if the file has changed since.

Fields:
  action             flaplab.action.ActionSpace (coefficient, DC and position limits, harmonics,
                     fixed frequency or frequency bounds)
  reward             flaplab.rewards.SquareWave (no rig) | Energy | Ratio (rig rewards)
  punishment         flaplab.rewards.Punishment for out-of-bounds actions (rig experiments)
  optimiser          a flaplab.optim.REGISTRY name, with optimiser_config its typed config
  episodes, seed     the planned budget and the seed (of the optimiser and of the SIL)
  rig                "shape" (no rig: the square wave), "sil" or "board" -- the default of
                     `flaplab train` when no --rig is given ("board" then needs --rig PORT)
  sil_options        query of the sil:// URL (e.g. "noise=1"); seed is added per run
  controller         SET_CONFIG values for the session (None keeps the device's own)
  episode_timing     unrecorded half periods and recorded periods per episode (rule 10)
  checkpoint_every   episodes between optimiser checkpoints (resume replays the rest)
  on_fault           "stop": an episode the device ends FAULTED stops the run (nothing recorded
                     for it; inspect the rig, then `flaplab resume DIR --clear-faults`);
                     "punish": it is recorded with the minimum punishment and the session clears
                     the fault itself (the experiment file is the deliberate decision; SIL only
                     by convention)
  twin               the path of an identified rig.toml (flaplab identify): the run is twin-assisted
                     (optimiser "twin", flaplab.twin: the optimiser learns on the twin and the rig
                     together); `flaplab train ... --twin rig.toml` sets it
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from . import protocol as P
from .action import ActionSpace, AxisSpec
from .errors import FlaplabError
from .optim import REGISTRY, OptimiserConfig
from .protocol.device_config import ControllerFields
from .rewards import Energy, Punishment, Ratio, SquareWave

RIG_KINDS = ("shape", "sil", "board")
REWARDS = {SquareWave.kind: SquareWave, Energy.kind: Energy, Ratio.kind: Ratio}


@dataclass(frozen=True)
class ControllerSettings(ControllerFields):
    """The controller and safety settings the session sends with SET_CONFIG: the fields of
    ControllerFields (generated from protocol/messages.toml [[config]]: unit, range, default per
    field). None keeps the device's value (GET_CONFIG); the position limits q1_limit_rad and
    q2_limit_rad are not here: they come from the action space's position limits, so the
    firmware checks exactly what the host checks."""

    def overrides(self) -> dict[str, float | int]:
        return {k: v for k, v in dataclasses.asdict(self).items() if v is not None}


@dataclass(frozen=True)
class EpisodeTiming:
    """Rule 10: SETTLE for unrecorded_half_periods half periods after the blend, then RECORD for
    recorded_periods periods. The report: "half a period head start before storing reward data;
    thus requiring 1.5 period to be executed per episode"."""

    unrecorded_half_periods: int = 1
    recorded_periods: int = 1

    def __post_init__(self):
        uhp_max = P.UNRECORDED_HALF_PERIODS_MAX
        rp_min, rp_max = P.RECORDED_PERIODS_MIN, P.RECORDED_PERIODS_MAX
        if not (
            0 <= self.unrecorded_half_periods <= uhp_max
            and rp_min <= self.recorded_periods <= rp_max
        ):
            raise FlaplabError(
                f"unrecorded_half_periods must be 0..{uhp_max} and recorded_periods "
                f"{rp_min}..{rp_max} (rule 8)"
            )


@dataclass(frozen=True)
class Experiment:
    name: str
    source: str
    action: ActionSpace
    reward: SquareWave | Energy | Ratio
    optimiser: str
    optimiser_config: OptimiserConfig
    episodes: int
    seed: int = 0
    punishment: Punishment | None = None
    rig: str = "shape"
    sil_options: str = "noise=1"
    controller: ControllerSettings = field(default_factory=ControllerSettings)
    episode_timing: EpisodeTiming = field(default_factory=EpisodeTiming)
    checkpoint_every: int = 25
    on_fault: str = "stop"
    twin: str | None = None
    notes: str = ""

    def __post_init__(self):
        self._check_types()
        if self.on_fault not in ("stop", "punish"):
            raise FlaplabError(
                f"experiment {self.name}: on_fault must be 'stop' or 'punish', got "
                f"{self.on_fault!r}"
            )
        if self.rig not in RIG_KINDS:
            raise FlaplabError(
                f"experiment {self.name}: rig must be one of {RIG_KINDS}, got {self.rig!r}"
            )
        if self.optimiser not in REGISTRY:
            raise FlaplabError(
                f"experiment {self.name}: unknown optimiser {self.optimiser!r} (known: "
                f"{', '.join(REGISTRY)})"
            )
        if self.optimiser_config.name != self.optimiser:
            raise FlaplabError(
                f"experiment {self.name}: optimiser_config is for {self.optimiser_config.name!r}, "
                f"not {self.optimiser!r}"
            )
        if (self.optimiser == "twin") != (self.twin is not None):
            raise FlaplabError(
                f"experiment {self.name}: the twin optimiser and a twin rig.toml go together "
                "(flaplab train ... --twin rig.toml sets both)"
            )
        if self.twin is not None and self.rig == "shape":
            raise FlaplabError(f"experiment {self.name}: a twin needs a rig experiment")
        if self.episodes < 1 or self.checkpoint_every < 1:
            raise FlaplabError(
                f"experiment {self.name}: episodes and checkpoint_every must be >= 1"
            )
        needs_rig = not isinstance(self.reward, SquareWave)
        if needs_rig and self.rig == "shape":
            raise FlaplabError(
                f"experiment {self.name}: a {self.reward.kind} reward needs a rig (sil or board)"
            )
        if not needs_rig and self.rig != "shape":
            raise FlaplabError(
                f"experiment {self.name}: the square-wave reward needs no rig; set rig='shape'"
            )
        if needs_rig:
            if self.punishment is None:
                raise FlaplabError(
                    f"experiment {self.name}: a rig experiment needs an out-of-bounds punishment"
                )
            if (
                self.action.q1.position_limit_deg is None
                or self.action.q2.position_limit_deg is None
            ):
                raise FlaplabError(
                    f"experiment {self.name}: a rig experiment needs position limits on both axes"
                )

    def _check_types(self) -> None:
        """Each setting has the type its field names (a clear error instead of a TypeError deep
        in the run); seed is an integer in [0, 2**32)."""
        expected: dict[str, tuple[type, ...]] = {
            "name": (str,),
            "source": (str,),
            "action": (ActionSpace,),
            "reward": tuple(REWARDS.values()),
            "optimiser": (str,),
            "optimiser_config": (OptimiserConfig,),
            "episodes": (int,),
            "seed": (int,),
            "punishment": (Punishment, type(None)),
            "rig": (str,),
            "sil_options": (str,),
            "controller": (ControllerSettings,),
            "episode_timing": (EpisodeTiming,),
            "checkpoint_every": (int,),
            "on_fault": (str,),
            "twin": (str, type(None)),
            "notes": (str,),
        }
        name = self.name if isinstance(self.name, str) else "?"
        for key, types in expected.items():
            value = getattr(self, key)
            if not isinstance(value, types) or (isinstance(value, bool) and bool not in types):
                want = " or ".join("None" if t is type(None) else t.__name__ for t in types)
                raise FlaplabError(
                    f"experiment {name}: {key} must be {want}, got {type(value).__name__} "
                    f"{value!r:.60}"
                )
        if not 0 <= self.seed < 2**32:
            raise FlaplabError(
                f"experiment {name}: seed must be an integer in [0, 2**32), got {self.seed}"
            )

    @property
    def needs_rig(self) -> bool:
        return self.rig != "shape"

    def replace(self, **changes) -> Experiment:
        return dataclasses.replace(self, **changes)

    def with_optimiser(self, name: str, config: OptimiserConfig | None = None) -> Experiment:
        """The same experiment with another optimiser (its default config unless given)."""
        if config is None:
            config = REGISTRY[name][0]()
        return dataclasses.replace(self, optimiser=name, optimiser_config=config)

    # ---- serialisation (config.json)
    def to_dict(self) -> dict[str, Any]:
        d = {
            "name": self.name,
            "source": self.source,
            "action": dataclasses.asdict(self.action),
            "reward": {"kind": self.reward.kind, **dataclasses.asdict(self.reward)},
            "punishment": None if self.punishment is None else dataclasses.asdict(self.punishment),
            "optimiser": self.optimiser,
            "optimiser_config": dataclasses.asdict(self.optimiser_config),
            "episodes": self.episodes,
            "seed": self.seed,
            "rig": self.rig,
            "sil_options": self.sil_options,
            "controller": dataclasses.asdict(self.controller),
            "episode_timing": dataclasses.asdict(self.episode_timing),
            "checkpoint_every": self.checkpoint_every,
            "on_fault": self.on_fault,
            "twin": self.twin,
            "notes": self.notes,
        }
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Experiment:
        try:
            a = d["action"]
            action = ActionSpace(
                q1=_build(AxisSpec, a["q1"]),
                q2=_build(AxisSpec, a["q2"]),
                frequency_hz=a.get("frequency_hz"),
                frequency_bounds_hz=None
                if a.get("frequency_bounds_hz") is None
                else tuple(a["frequency_bounds_hz"]),
            )
            r = dict(d["reward"])
            reward = _build(REWARDS[r.pop("kind")], r)
            opt_cfg = _build(REGISTRY[d["optimiser"]][0], d["optimiser_config"])
            return cls(
                name=d["name"],
                source=d["source"],
                action=action,
                reward=reward,
                punishment=None if d["punishment"] is None else _build(Punishment, d["punishment"]),
                optimiser=d["optimiser"],
                optimiser_config=opt_cfg,
                episodes=int(d["episodes"]),
                seed=int(d["seed"]),
                rig=d["rig"],
                sil_options=d.get("sil_options", ""),
                controller=_build(ControllerSettings, d.get("controller", {})),
                episode_timing=_build(EpisodeTiming, d.get("episode_timing", {})),
                checkpoint_every=int(d.get("checkpoint_every", 25)),
                on_fault=d.get("on_fault", "stop"),
                twin=d.get("twin"),
                notes=d.get("notes", ""),
            )
        except FlaplabError:
            raise
        except (KeyError, TypeError, ValueError) as exc:
            raise FlaplabError(
                f"the stored experiment config is invalid ({type(exc).__name__}: {exc})"
            ) from None


def _build(cls, d: dict[str, Any]):
    """cls(**d) with JSON lists turned back into the tuples frozen configs hold."""
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    unknown = set(d) - names
    if unknown:
        raise FlaplabError(f"{cls.__name__}: unknown settings {sorted(unknown)}")
    return cls(**{k: _tuples(v) for k, v in d.items()})


def _tuples(v):
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


# ------------------------------------------------------------------------------------------------
# finding experiment files


def experiments_dir() -> Path:
    """The report's experiment files: package data of flaplab (flaplab/experiment_files/), so an
    installed flaplab has them without its checkout."""
    return Path(__file__).resolve().parent / "experiment_files"


def list_experiments() -> list[str]:
    return sorted(p.stem for p in experiments_dir().glob("*.py") if not p.stem.startswith("_"))


def load_experiment(name_or_path: str) -> Experiment:
    """An experiment by name (flaplab/experiment_files/<name>.py) or by the path of a .py file.

    Anything wrong with the file -- not a .py file, a syntax error, an import that fails, a
    setting of the wrong type, an exception while it runs -- is one FlaplabError naming the file
    and, where there is one, its line."""
    p = Path(name_or_path)
    if p.suffix == ".py" or p.exists():
        path = p
    else:
        path = experiments_dir() / f"{name_or_path}.py"
    if not path.is_file():
        known = ", ".join(list_experiments())
        raise FlaplabError(f"no experiment {name_or_path!r} (known: {known})")
    if path.suffix != ".py":
        hint = (
            "; a run's config.json continues with `flaplab resume RUN_DIR`"
            if path.suffix == ".json"
            else ""
        )
        raise FlaplabError(
            f"{path} is not an experiment file (a .py file defining EXPERIMENT){hint}"
        )
    spec = importlib.util.spec_from_file_location(f"flaplab_experiment_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise FlaplabError(f"{path} cannot be loaded as a Python file")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except FlaplabError as exc:
        raise FlaplabError(f"experiment file {path}{_line_in(exc, path)}: {exc}") from None
    except SyntaxError as exc:
        raise FlaplabError(
            f"experiment file {path}, line {exc.lineno}: syntax error: {exc.msg}"
        ) from None
    except ImportError as exc:
        raise FlaplabError(
            f"experiment file {path}{_line_in(exc, path)}: cannot import: {exc}"
        ) from None
    except Exception as exc:  # noqa: BLE001 - a user's file: any error is reported, not raised
        raise FlaplabError(
            f"experiment file {path}{_line_in(exc, path)}: {type(exc).__name__}: {exc}"
        ) from None
    exp = getattr(module, "EXPERIMENT", None)
    if not isinstance(exp, Experiment):
        raise FlaplabError(f"experiment file {path} defines no EXPERIMENT = Experiment(...)")
    return exp


def _line_in(exc: BaseException, path: Path) -> str:
    """', line N' of the last traceback frame in the experiment file itself ('' if none)."""
    line = None
    tb = exc.__traceback__
    target = str(path.resolve())
    while tb is not None:
        if str(Path(tb.tb_frame.f_code.co_filename).resolve()) == target:
            line = tb.tb_lineno
        tb = tb.tb_next
    return f", line {line}" if line is not None else ""


# ------------------------------------------------------------------------------------------------
# shared values of the report's experiments (the experiment files use these)

#: Report 5.3.2: q1 at most 180 deg from the stable equilibrium, q2 at most 90 deg from mid-wing.
Q1_LIMIT_DEG = 180.0
Q2_LIMIT_DEG = 90.0
#: The square wave of 5.3.1: the report plots it over 0 <= t <= 2 pi (figures 5.4-5.8), so its
#: period is 2 pi seconds (fundamental 1/(2 pi) Hz).
SQUARE_PERIOD_S = 2.0 * math.pi
