"""Twin-assisted optimisation: learn on the identified twin (cheap) and the rig (expensive) at once.

    flaplab train energy_board --rig /dev/ttyACM0 --twin rig.toml [--refit-every 10]

The run loop (flaplab.train) is unchanged: every rig episode is one ask -> rig episode -> record ->
tell, stored and resumable like any other. The optimiser "twin" (TwinAssisted) owns the twin: a
SIL of the identified rig.toml (flaplab identify) running the same firmware core with the rig's
own controller config (read back from the device), with the SIL's sensor model on (below). Its
episodes are stored as such in <run>/twin/episodes/ (a run directory of kind "twin":
episodes.jsonl, no telemetry), beside the run's own copy of rig.toml (<run>/twin/rig.toml) and of
its identification episodes. Each twin episode runs on a fresh twin keyed by its index
(TwinRunner), so it depends on its action and index only.

The model (a GP on the rig-minus-twin residual, "transfer" in the multi-fidelity sense):

    R_rig(z) = R_twin(z) + r(z),   r ~ GP (BoTorch SingleTaskGP: its default RBF ARD kernel with
                                   the dimension-scaled lengthscale prior, learnt noise)

fitted to the residuals of the rig episodes so far (with fewer than 3, r is a constant: their mean).
Its hyperparameters are fitted by L-BFGS (at most `gp_fit_maxiter` iterations) warm-started
from the previous rig episode's fit; every `gp_fresh_fit_every`-th fit also starts from the
prior's mode and the better marginal likelihood wins. Torch runs on one thread for it (the
matrices are tiny; threads only add synchronisation on a loaded machine). The warm start is in
the optimiser's state, so a resumed run fits as the uninterrupted one did.

The corrected objective R_twin(z) + mu_r(z) is searched on the twin by CMA-ES (pycma): a first
search of at most `twin_init_episodes` from the centre of the box, then `twin_round_episodes`
per round from the best corrected point. The first search is `twin_starts` independent CMA-ES
searches from the centre (seeded apart), each for `twin_start_episodes` or to its first stall
(`twin_patience` episodes without a better value); the best of them goes on. A search restarts
from its best point with half the step whenever cma's own criteria stop it, and with the full
step at a stall; it ends at a stall after which `twin_stall_restarts` restart(s) in a row found
nothing better, or when the first search has run `twin_init_episodes`. Why: the ratio's reward
has basins a local search does not leave -- one start from the centre ended on rig 9101 at 12.0
where the best known is 24.8 (the old reference, a random-start CMA-ES, found 12.5 there), and
with one start and no restart the search on rig 9104 ended on a plateau at 13.3 (best 24.3);
the energy's optimum, no motion at the centre, costs the three starts' 400 episodes each and
one restart (about 1,600 twin episodes).
The rig episode goes to one of the `candidates` best twin points by corrected mean that
the rig has not run yet: the one of highest expected improvement over the best rig reward so far
under the residual GP (the first rig episode: the twin's best). A point the rig already ran is
never sent again (the rig's reward noise is small: a repeat teaches almost nothing; the previous
version, choosing by UCB over every twin point, re-ran the rig's best point in most of its rig
episodes).

When is a rig episode worth it: when that candidate's expected improvement is at least
`min_gain_fraction` of the twin rewards' spread; if not, the twin searches another round first
(at most `max_rounds` rounds per rig episode; then the best candidate goes to the rig anyway,
since the loop asks for one).

The twin's sensor (`twin_noise`, default 1): the SIL's AS5047 model (14-bit quantisation,
`twin_noise` x 0.01 deg rms), as on the rig -- the rig's effort carries its encoder's noise
through the PID, which the ratio reward (integral u / integral u^2) feels strongly: a noise-free
twin rates small-effort motions about twice as high as the rig does. 0: an ideal, noise-free
sensor.

Refit (`refit_every` N > 0): after every N rig episodes the twin is refitted from the recorded
rig episodes' telemetry together with the identification episodes beside rig.toml
(flaplab_sim.identify.fit), written as <run>/twin/rig-<n>.toml, and later twin episodes run on it;
the twin's values at the rig points are then re-evaluated (the residuals must refer to the new
twin) and a whole new search runs on the new twin (as the first search, but one start, from the
best rig point by corrected mean), since the old twin's search points say nothing of the new
one's optimum.
With refits the rig's telemetry is recorded at the identification rate (telemetry_decimation 13).

Storage: a twin episode's line is flushed when it is recorded and fsync'ed before the next rig
episode (one fsync per twin episode was a tenth of its cost); one lost to a crash of the machine
is simply run again on resume. A twin episode's fresh twin is closed without the soft stop to
rest (it is thrown away).

Resume: the twin episodes recorded in <run>/twin/ are served back in order (their actions must
match, as for rig episodes), so a resumed run asks exactly the rig actions of the uninterrupted
one; later twin episodes run on their own fresh twins as in the uninterrupted run.
"""

from __future__ import annotations

import math
import shutil
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import cma
import numpy as np
from scipy.stats import norm

from flaplab_sim import identify as sid
from flaplab_sim.rig import RigParams
from flaplab_sim.rigfile import RigFileError, dump_rig, load_rig

from .errors import FlaplabError
from .identify import controller_of, episodes_path, twin_url
from .optim.base import Optimiser, OptimiserConfig
from .runs import RunDir
from .session import RigError, RigSession
from .train import RigEvaluator, sil_url_at

TWIN_DIR = "twin"
TWIN_TOML = "rig.toml"
#: Telemetry rate of rig episodes when the twin is refitted from them (the identification's).
REFIT_TELEMETRY_DECIMATION = 13


@dataclass(frozen=True)
class TwinConfig(OptimiserConfig):
    """Settings of the twin-assisted optimiser (see the module docstring)."""

    name: ClassVar[str] = "twin"
    twin_init_episodes: int = 6600
    twin_starts: int = 3
    twin_start_episodes: int = 1200
    twin_patience: int = 400
    twin_stall_restarts: int = 1
    twin_round_episodes: int = 24
    max_rounds: int = 1
    sigma_init: float = 0.15
    sigma_round: float = 0.08
    beta: float = 1.0
    min_gain_fraction: float = 0.002
    refit_every: int = 0
    twin_noise: float = 1.0
    candidates: int = 32
    gp_fit_maxiter: int = 60
    gp_fresh_fit_every: int = 5

    def __post_init__(self) -> None:
        for name in (
            "twin_init_episodes",
            "twin_starts",
            "twin_start_episodes",
            "twin_round_episodes",
            "max_rounds",
            "candidates",
            "gp_fit_maxiter",
        ):
            if getattr(self, name) < 1:
                raise FlaplabError(f"{name} must be >= 1, got {getattr(self, name)!r}")
        if self.twin_patience < 0:
            raise FlaplabError(f"twin_patience must be >= 0, got {self.twin_patience!r}")
        if self.twin_stall_restarts < 0:
            raise FlaplabError(
                f"twin_stall_restarts must be >= 0, got {self.twin_stall_restarts!r}"
            )
        if self.gp_fresh_fit_every < 0:
            raise FlaplabError(f"gp_fresh_fit_every must be >= 0, got {self.gp_fresh_fit_every!r}")
        if self.refit_every < 0:
            raise FlaplabError(f"refit_every must be >= 0, got {self.refit_every!r}")
        if not (0 < self.sigma_init <= 1 and 0 < self.sigma_round <= 1):
            raise FlaplabError("sigma_init and sigma_round must be in (0, 1]")
        if not (math.isfinite(self.twin_noise) and self.twin_noise >= 0):
            raise FlaplabError(f"twin_noise must be finite and >= 0, got {self.twin_noise!r}")
        if not (self.beta >= 0 and self.min_gain_fraction >= 0):
            raise FlaplabError("beta and min_gain_fraction must be >= 0")


class TwinRunner:
    """Runs twin episodes, records them in <run>/twin/episodes/, serves recorded ones back on
    resume. rig_config: a callable returning the rig's CONFIG (its session opens after replay).

    Every twin episode runs on a fresh twin (`sil://...&episode=INDEX`, about a millisecond to
    open): it starts at rest, its sensor noise is keyed by the run's seed and the twin episode's
    index, so a twin episode's reward depends on nothing but its action and index (a resumed run
    gets the uninterrupted run's twin rewards bit for bit), and no twin episode inherits a state
    an earlier one left (a wing wrapped past +-180 deg after a RUNAWAY, a tracking error that
    outlives CLEAR_FAULTS). A twin episode whose fault the twin cannot clear scores the flat
    fault punishment and says so in its record ("twin_error")."""

    def __init__(
        self,
        run_dir: Path,
        experiment,
        rig_config,
        twin_toml: Path,
        noise: float = 1.0,
        seed: int = 0,
    ):
        self.noise = float(noise)
        self.seed = int(seed)
        self.run_dir = Path(run_dir)
        self.path = self.run_dir / TWIN_DIR / "episodes"
        self.experiment = experiment
        self.rig_config = rig_config
        self.toml = Path(twin_toml)
        if (self.path / "config.json").exists():
            self.run, partial = RunDir.open(self.path)
            if partial:
                self.run.cut_partial_line()
        else:
            self.run = RunDir.create(
                self.path, {"kind": "twin", "rig": str(self.toml)}, target_episodes=0
            )
        self._twin_experiment = None
        self.current_toml = self.toml

    @property
    def recorded(self) -> int:
        return len(self.run.episodes)

    def _experiment(self):
        """The experiment as the twin runs it: the rig's own controller config (read once)."""
        if self._twin_experiment is None:
            ctl = controller_of(self.rig_config())
            ctl = ctl.__class__(**{**ctl.overrides(), "telemetry_decimation": 0})
            self._twin_experiment = self.experiment.replace(controller=ctl, on_fault="punish")
        return self._twin_experiment

    def _evaluate(self, index: int, z: np.ndarray) -> tuple[float, dict[str, Any]]:
        exp = self._experiment()
        url = sil_url_at(twin_url(self.current_toml, seed=self.seed, noise=self.noise), index)
        # a fresh twin for this index already: no SIL_RESTART (that would key it by episode 0)
        evaluator = RigEvaluator(exp, RigSession.open(url, exp), keyed=False)
        try:
            outcome = evaluator(np.asarray(z, dtype=np.float64))
            return float(outcome.reward), outcome.record
        except RigError as exc:  # a fault the fresh twin could not clear: that episode's score
            assert exp.punishment is not None  # a rig experiment has one
            reward = exp.punishment.reward(0.0)
            return reward, {"action": [float(v) for v in z], "twin_error": str(exc)}
        finally:
            # this twin is thrown away: no soft stop to rest (a fifth of a twin episode)
            evaluator.rig.close(stop=False)

    def reopen(self, toml: Path) -> None:
        """Later twin episodes run on the twin of `toml` (a refit)."""
        self.current_toml = Path(toml)

    def __call__(self, index: int, z: np.ndarray, purpose: str) -> float:
        """The twin's reward of z: recorded episode `index` if there is one, else a new one."""
        if index < self.recorded:
            rec = self.run.episodes[index]
            if not np.allclose(rec["action"], z, rtol=0.0, atol=1e-9):
                raise FlaplabError(
                    f"replaying twin episode {index}: the optimiser asks a different action than "
                    "the run recorded (different software versions?)"
                )
            return float(rec["reward"])
        if index != self.recorded:
            raise FlaplabError(f"twin episode {index} asked with {self.recorded} recorded")
        reward, fields = self._evaluate(index, z)
        record = {
            "episode": index,
            **fields,
            "reward": reward,
            "fidelity": "twin",
            "purpose": purpose,
            "twin": str(self.current_toml),
        }
        # flushed, not fsync'ed one by one (5 ms each, a tenth of a twin episode): sync() makes
        # them durable before every rig episode; one lost to a crash of the machine is run again
        # on resume (it depends only on its action and index)
        self.run.append_episode(record, sync=False)
        return reward

    def sync(self) -> None:
        """Make the twin episodes recorded so far durable (before each rig episode)."""
        self.run.sync()

    def close(self) -> None:
        """Nothing stays open between twin episodes (each has its own twin)."""

    def finish(self) -> None:
        self.run.close()


class TwinAssisted(Optimiser):
    """Ask/tell over the rig's episodes; the twin episodes happen inside ask (module docstring)."""

    def __init__(self, config: TwinConfig, dim: int, seed: int, budget: int):
        super().__init__(config, dim, seed, budget)
        self.config: TwinConfig = config
        self.runner: TwinRunner | None = None
        self._refit: Callable[[int], Path | None] | None = None  # n_rig -> a refitted rig.toml
        self._twin_calls = 0
        self._Zt = np.zeros((0, dim))  # twin-evaluated points (current twin)
        self._Yt = np.zeros(0)
        self._Zr = np.zeros((0, dim))  # rig-evaluated points
        self._Yr = np.zeros(0)
        self._Tr = np.zeros(0)  # the twin's reward at each rig point (current twin)
        self._outstanding: tuple[np.ndarray, float] | None = None
        self._refits = 0
        self._hyper: dict[str, np.ndarray] | None = None  # the residual GP's last fit
        self._fresh_search = False  # a refitted twin not searched yet
        self.decisions: list[dict[str, Any]] = []

    # ---- wiring (flaplab.train) -----------------------------------------------------------------
    def attach(self, runner: TwinRunner, refit: Callable[[int], Path | None] | None = None) -> None:
        self.runner = runner
        self._refit = refit

    def _twin(self, z: np.ndarray, purpose: str) -> float:
        if self.runner is None:
            raise FlaplabError("the twin optimiser has no twin attached (train --twin rig.toml)")
        y = self.runner(self._twin_calls, z, purpose)
        self._twin_calls += 1
        self._Zt = np.vstack([self._Zt, z[None, :]])
        self._Yt = np.append(self._Yt, y)
        return y

    # ---- the residual model -----------------------------------------------------------------
    def _residual_model(self):
        """(predict(Z) -> (mean, std)) of r = R_rig - R_twin (see the module docstring: the fit)."""
        r = self._Yr - self._Tr
        n = len(r)
        if n == 0:
            return lambda Z: (np.zeros(len(Z)), np.full(len(Z), np.inf))
        if n < 3:
            spread = float(np.std(r)) if n > 1 else abs(float(r[0])) + 1e-9
            return lambda Z: (np.full(len(Z), float(np.mean(r))), np.full(len(Z), spread))
        # torch and BoTorch: heavy, loaded only once a residual model is needed
        import torch  # noqa: PLC0415
        from botorch.fit import fit_gpytorch_mll  # noqa: PLC0415
        from botorch.models import SingleTaskGP  # noqa: PLC0415
        from botorch.models.transforms.outcome import Standardize  # noqa: PLC0415
        from gpytorch.mlls import ExactMarginalLogLikelihood  # noqa: PLC0415

        from .optim.bo import _one_torch_thread  # noqa: PLC0415 (imports torch)

        cfg = self.config
        X = torch.tensor((self._Zr + 1.0) / 2.0, dtype=torch.float64)
        Y = torch.tensor(r, dtype=torch.float64).unsqueeze(-1)
        # warm start from the last fit's hyperparameters; every gp_fresh_fit_every-th fit also
        # from the prior's mode (the better marginal likelihood wins), so a poor local optimum of
        # the hyperparameters does not persist
        starts: list[dict[str, np.ndarray] | None] = [self._hyper]
        if self._hyper is None or (cfg.gp_fresh_fit_every and n % cfg.gp_fresh_fit_every == 0):
            starts = [None] + ([self._hyper] if self._hyper is not None else [])
        best, best_value = None, -math.inf
        with _one_torch_thread(), torch.random.fork_rng(devices=[]), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for k, init in enumerate(starts):
                torch.manual_seed(self.seed * 7919 + n * 2 + k)
                model = SingleTaskGP(X, Y, outcome_transform=Standardize(m=1))
                if init is not None:
                    with torch.no_grad():
                        for name, p in model.named_parameters():
                            p.copy_(torch.as_tensor(init[name], dtype=p.dtype).reshape(p.shape))
                mll = ExactMarginalLogLikelihood(model.likelihood, model)
                try:
                    fit_gpytorch_mll(
                        mll,
                        optimizer_kwargs={"options": {"maxiter": cfg.gp_fit_maxiter}},
                        max_attempts=1,
                    )
                except Exception:  # noqa: BLE001 - a failed fit keeps its initial values
                    pass
                model.train()
                value = 0.0
                if len(starts) > 1:
                    with torch.no_grad():
                        value = float(mll(model(*model.train_inputs), model.train_targets).sum())
                if best is None or (math.isfinite(value) and value > best_value):
                    best, best_value = model, value
            assert best is not None  # starts is never empty
            model = best
            model.eval()
            self._hyper = {name: p.detach().numpy().copy() for name, p in model.named_parameters()}

        def predict(Z: np.ndarray):
            with _one_torch_thread(), torch.no_grad():
                post = model.posterior(torch.tensor((Z + 1.0) / 2.0, dtype=torch.float64))
                mean = post.mean.squeeze(-1).numpy()
                std = post.variance.clamp_min(0).sqrt().squeeze(-1).numpy()
            return mean, std

        return predict

    # ---- the twin search ------------------------------------------------------------------------
    def _best_point(self, predict) -> tuple[np.ndarray, float]:
        """The twin point of the best corrected value, and that value."""
        values = self._Yt + predict(self._Zt)[0]
        k = int(np.argmax(values))
        return self._Zt[k], float(values[k])

    def _search(self, predict, episodes: int, sigma: float, round_: int) -> None:
        """A round: `episodes` twin episodes of CMA-ES on the corrected objective from the best
        corrected point so far (restarting with half the step when cma's own criteria stop it)."""
        x0, v0 = self._best_point(predict)
        _CMASearch(self, predict, x0, v0, sigma, (round_, 0)).run(episodes)

    def _first_search(self, predict, key: int) -> None:
        """The first search on a twin (module docstring): `twin_starts` independent CMA-ES
        searches from the centre (on a refitted twin: one, from the best point), each for
        `twin_start_episodes` or until its first stall; then the best of them goes on until the
        stall rule ends it or the first search has run `twin_init_episodes` twin episodes."""
        cfg = self.config
        used = 0
        n_starts = 1  # a refitted twin: one search from the rig's best point (in its basin)
        if len(self._Yt) == 0:  # the first search looks at its starting point too
            self._twin(np.zeros(self.dim), "search")
            used, n_starts = 1, cfg.twin_starts
        x0, v0 = self._best_point(predict)
        starts = []
        for k in range(n_starts):
            # each start measures its progress against its own best (a later start is not
            # stalled by an earlier one's better value)
            search = _CMASearch(
                self,
                predict,
                x0,
                v0,
                cfg.sigma_init,
                (key, k),
                cfg.twin_patience,
                cfg.twin_stall_restarts,
            )
            used += search.run(
                min(cfg.twin_start_episodes, cfg.twin_init_episodes - used), pause_at_stall=True
            )
            starts.append(search)
            if used >= cfg.twin_init_episodes:
                break
        best = max(starts, key=lambda s: s.top)
        if used < cfg.twin_init_episodes:
            best.run(cfg.twin_init_episodes - used)

    def ask(self) -> np.ndarray:
        if self._outstanding is not None:
            raise RuntimeError("ask() called twice without tell()")
        n_rig = len(self._Yr)
        if self._refit is not None and self.config.refit_every and n_rig:
            if (
                n_rig % self.config.refit_every == 0
                and self._refits < n_rig // self.config.refit_every
            ):
                self._do_refit(n_rig)
        predict = self._residual_model()
        if len(self._Yt) == 0 or self._fresh_search:
            # the first search (from the centre), or a refitted twin's (from the best rig point)
            self._first_search(predict, 0 if len(self._Yt) == 0 else 10**6 + self._refits)
            self._fresh_search = False
        decision: dict[str, Any] = {}
        k = -1
        for round_ in range(self.config.max_rounds):
            if round_ > 0 or n_rig > 0:
                self._search(
                    predict,
                    self.config.twin_round_episodes,
                    self.config.sigma_round,
                    1 + n_rig * self.config.max_rounds + round_,
                )
            k, decision = self._choose(predict, n_rig, round_)
            if (
                n_rig == 0
                or decision["expected_improvement"]
                >= self.config.min_gain_fraction * (decision["scale"])
            ):
                break
        self.decisions.append(decision)
        if self.runner is not None:
            self.runner.sync()
        z = self._Zt[k].copy()
        self._outstanding = (z, float(self._Yt[k]))
        return z

    def _choose(self, predict, n_rig: int, round_: int) -> tuple[int, dict[str, Any]]:
        """The twin point for the next rig episode: among the `candidates` best twin points by
        corrected mean (R_twin + mu_r) that the rig has not run yet, the one of highest expected
        improvement over the best rig reward (the first rig episode: the best corrected mean).
        A point the rig already ran is never sent again: its rig reward is known to the rig's
        noise, so running it again would teach (almost) nothing."""
        mean, std = predict(self._Zt)
        std = np.where(np.isfinite(std), std, 0.0)
        corrected = self._Yt + mean
        fresh = np.ones(len(self._Zt), dtype=bool)
        for zr in self._Zr:
            fresh &= np.abs(self._Zt - zr).max(axis=1) > 1e-12
        if not fresh.any():  # every twin point ran on the rig (tiny twin searches)
            fresh[:] = True
        order = [int(i) for i in np.argsort(-corrected, kind="stable") if fresh[i]]
        top = order[: self.config.candidates]
        if n_rig == 0:
            k = top[0]
            gains = [math.inf]
        else:
            gains = [self._expected_improvement(corrected[i], std[i]) for i in top]
            k = top[int(np.argmax(gains))]
        scale = max(1e-9, float(np.std(self._Yt)) if len(self._Yt) > 1 else 1.0)
        return k, {
            "rig_episode": n_rig,
            "rounds": round_ + 1,
            "twin_episodes": int(self._twin_calls),
            "predicted": float(corrected[k]),
            "residual_std": float(std[k]),
            "expected_improvement": float(max(gains)),
            "scale": scale,
        }

    def _expected_improvement(self, mu: float, sigma: float) -> float:
        if len(self._Yr) == 0:
            return math.inf
        best = float(np.max(self._Yr))
        if sigma <= 0:
            return max(mu - best, 0.0)
        u = (mu - best) / sigma
        return float(sigma * (u * norm.cdf(u) + norm.pdf(u)))

    def _do_refit(self, n_rig: int) -> None:
        assert self._refit is not None and self.runner is not None  # ask(): attached, refitting
        toml = self._refit(n_rig)
        self._refits += 1
        if toml is None:
            return
        self.runner.reopen(toml)
        # the twin's values at the rig points, on the new twin; its search starts from them
        self._Zt = np.zeros((0, self.dim))
        self._Yt = np.zeros(0)
        self._Tr = np.array([self._twin(z, "refit") for z in self._Zr])
        self._fresh_search = True  # a new twin: a whole search on it, not a round

    def tell(self, z: np.ndarray, reward: float) -> None:
        if self._outstanding is None:
            raise RuntimeError("tell() without a preceding ask()")
        z = np.asarray(z, dtype=np.float64)
        asked, twin_value = self._outstanding
        if not np.array_equal(z, asked):  # a run resumed with --force: the twin's value at z
            twin_value = self._twin(z, "forced")
        self._Zr = np.vstack([self._Zr, z[None, :]])
        self._Yr = np.append(self._Yr, float(reward))
        self._Tr = np.append(self._Tr, twin_value)
        self._outstanding = None

    def recommend(self) -> np.ndarray:
        if len(self._Yr) == 0:
            return np.zeros(self.dim)
        return self._Zr[int(np.argmax(self._Yr))].copy()

    def state_dict(self) -> dict[str, Any]:
        return {
            "kind": "twin",
            "dim": self.dim,
            "twin_calls": self._twin_calls,
            "Zt": self._Zt.copy(),
            "Yt": self._Yt.copy(),
            "Zr": self._Zr.copy(),
            "Yr": self._Yr.copy(),
            "Tr": self._Tr.copy(),
            "refits": self._refits,
            "fresh_search": self._fresh_search,
            "hyper": None if self._hyper is None else {k: v.copy() for k, v in self._hyper.items()},
            "outstanding": None
            if self._outstanding is None
            else (self._outstanding[0].copy(), self._outstanding[1]),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("kind") != "twin" or int(state.get("dim", -1)) != self.dim:
            raise ValueError(f"not a twin-optimiser state for dim {self.dim}")
        self._twin_calls = int(state["twin_calls"])
        self._Zt = np.asarray(state["Zt"], dtype=np.float64).reshape(-1, self.dim).copy()
        self._Yt = np.asarray(state["Yt"], dtype=np.float64).copy()
        self._Zr = np.asarray(state["Zr"], dtype=np.float64).reshape(-1, self.dim).copy()
        self._Yr = np.asarray(state["Yr"], dtype=np.float64).copy()
        self._Tr = np.asarray(state["Tr"], dtype=np.float64).copy()
        self._refits = int(state["refits"])
        self._fresh_search = bool(state.get("fresh_search", False))
        hyper = state.get("hyper")
        self._hyper = None if hyper is None else {k: np.asarray(v).copy() for k, v in hyper.items()}
        out = state["outstanding"]
        self._outstanding = None if out is None else (np.asarray(out[0]).copy(), float(out[1]))


class _CMASearch:
    """One CMA-ES search of the corrected objective on the twin, run in pieces (run(n)).

    From x0 with step sigma; when cma's own termination criteria fire it restarts from its best
    point with half the step (so a long search keeps refining instead of asking a collapsed
    distribution). patience > 0: a stall is `patience` episodes in a row that brought no better
    corrected value than its best by 0.1 % of its magnitude; a stall restarts it from its best
    point with the full step (a plateau is left by a wider search, not by a narrower one), and it
    ends at a stall after which `stall_restarts` restarts in a row found nothing better. Seeds:
    (the optimiser's seed, key, restart), so a search is a function of its key and its values."""

    def __init__(self, owner, predict, x0, v0, sigma, key, patience=0, stall_restarts=0):
        """x0: a twin point, v0 its corrected value (the search's best to begin with)."""
        self.owner, self.predict, self.sigma, self.key = owner, predict, sigma, key
        self.patience, self.stall_restarts = patience, stall_restarts
        self.best_x = np.clip(np.asarray(x0, dtype=np.float64), -1.0, 1.0)
        self.top = float(v0)
        self.since, self.top_at_stall, self.fruitless = 0, -math.inf, 0
        self.restart, self.halvings = 0, 0
        self.es = None
        self.ended = False

    def _stalled(self) -> bool:
        return bool(self.patience) and self.since >= self.patience

    def run(self, n: int, pause_at_stall: bool = False) -> int:
        """Up to n twin episodes (the last generation cut to fit); returns how many it ran.
        pause_at_stall: return at a stall, before deciding on it (run again to go on)."""
        done = 0
        while done < n and not self.ended:
            if self._stalled():
                if pause_at_stall:
                    break
                self.fruitless = self.fruitless + 1 if self.top <= self.top_at_stall else 1
                if self.fruitless > self.stall_restarts:
                    self.ended = True
                    break
                self.top_at_stall, self.since, self.halvings = self.top, 0, 0
                self.es, self.restart = None, self.restart + 1
            if self.es is not None and self.es.stop():  # cma's own criteria: a narrower step
                self.halvings = min(self.halvings + 1, 6)
                self.es, self.restart = None, self.restart + 1
            if self.es is None:
                seed = np.random.SeedSequence(
                    [self.owner.seed, *self.key, self.restart]
                ).generate_state(1)[0]
                opts = {
                    "bounds": [-1.0, 1.0],
                    "seed": int(seed % 2**31) + 1,
                    "verbose": -9,
                    "popsize": max(6, 4 + int(3 * math.log(self.owner.dim))),
                }
                self.es = cma.CMAEvolutionStrategy(self.best_x, self.sigma / 2**self.halvings, opts)
            X = [np.clip(np.asarray(x, dtype=np.float64), -1.0, 1.0) for x in self.es.ask()]
            X = X[: n - done]
            ys = np.array([self.owner._twin(x, "search") for x in X])
            done += len(X)
            values = ys + self.predict(np.array(X))[0]
            g = int(np.argmax(values))
            if not math.isfinite(self.top) or values[g] > self.top + 1e-3 * abs(self.top):
                self.top, self.best_x, self.since = float(values[g]), X[g], 0
            else:
                self.since += len(X)
            if len(X) == self.es.popsize:
                self.es.tell(X, list(-values))
            else:  # a cut generation cannot be told: the next piece starts a new distribution
                self.es, self.restart = None, self.restart + 1
        return done


# ------------------------------------------------------------------------------------------------
# wiring into a run (flaplab.train calls these)


def prepare_run_twin(run_dir: Path, twin_source: str | Path) -> Path:
    """Copy the twin's rig.toml (and its identification episodes) into the run directory, so the
    run resumes on its own copy; returns the copy's path. A bad file is a clear error first."""
    src = Path(twin_source)
    try:
        load_rig(src)
    except RigFileError as exc:
        raise FlaplabError(str(exc)) from None
    dst_dir = Path(run_dir) / TWIN_DIR
    dst_dir.mkdir(parents=True, exist_ok=True)
    dst = dst_dir / TWIN_TOML
    if not dst.exists():
        shutil.copyfile(src, dst)
        if episodes_path(src).is_file():
            shutil.copyfile(episodes_path(src), episodes_path(dst))
    return dst


def check_twin_file(path: str | Path) -> None:
    try:
        load_rig(path)
    except RigFileError as exc:
        raise FlaplabError(str(exc)) from None


def attach_twin(optimiser, run, experiment, rig_config, log=None) -> TwinRunner:
    """Give a TwinAssisted optimiser its twin (the run's copy of rig.toml) and its refit."""
    twin_toml = Path(run.path) / TWIN_DIR / TWIN_TOML
    runner = TwinRunner(
        run.path,
        experiment,
        rig_config,
        twin_toml,
        noise=optimiser.config.twin_noise,
        seed=optimiser.seed,
    )

    def refit(n_rig: int) -> Path | None:
        return refit_twin(run, twin_toml, n_rig, log)

    optimiser.attach(runner, refit)
    return runner


def refit_twin(run, twin_toml: Path, n_rig: int, log=None) -> Path | None:
    """The twin refitted from the identification episodes and the run's first n_rig rig
    episodes with telemetry; None if there is nothing to fit. Deterministic for the data."""
    out = Path(run.path) / TWIN_DIR / f"rig-{n_rig}.toml"
    records = []
    ids = episodes_path(twin_toml)
    if ids.is_file():
        with np.load(ids) as d:
            k = 0
            while f"{k:04d}/sample_index" in d.files:
                tel = {n: d[f"{k:04d}/{n}"] for n in ("sample_index", "q1_rad", "q2_cmd_rad")}
                tel["u_counts"] = d[f"{k:04d}/u_counts"]
                records.append(sid.Record.from_telemetry(tel, float(d[f"{k:04d}/loop_rate_hz"])))
                k += 1
    for e in range(n_rig):
        tel = run.telemetry(e)
        rec = run.episodes[e]
        if tel is None or len(tel.get("sample_index", ())) < 64:
            continue
        rate = (rec.get("result") or {}).get("loop_rate_hz")
        if rate:
            records.append(sid.Record.from_telemetry(tel, float(rate)))
    if not records:
        return None
    t0 = time.perf_counter()
    try:
        fit = sid.fit(records, RigParams())
    except ValueError as exc:
        if log:
            log(f"twin refit after {n_rig} rig episodes failed ({exc}); keeping the twin")
        return None
    dump_rig(
        fit.params,
        out,
        identification={"refit_after_rig_episodes": n_rig, "estimates": fit.table()},
        comment=f"twin refitted from {len(records)} episodes after {n_rig} rig episodes",
    )
    if log:
        log(f"twin refitted from {len(records)} episodes ({time.perf_counter() - t0:.1f} s): {out}")
    return out
