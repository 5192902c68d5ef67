"""What each method does beyond the contract: CMA-ES restarts and noise handling, BO's Sobol
start, trust region, training-set cap and recommendation; both on the square-wave objective."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from optim_helpers import FAST_BO, drive, noisy, sphere

from flaplab.errors import FlaplabError
from flaplab.experiments import load_experiment
from flaplab.optim.bo import BayesOpt, BOConfig
from flaplab.optim.cmaes import CMAES, CMAESConfig
from flaplab.train import ShapeEvaluator

# ---- CMA-ES ------------------------------------------------------------------------------------


def test_cmaes_converges_on_a_sphere_inside_the_box():
    centre = np.linspace(-0.7, 0.8, 8)
    opt = CMAES(CMAESConfig(noise_handling="none", restarts="none"), dim=8, seed=0, budget=1500)
    drive(opt, sphere(centre), 1500)
    assert np.sum((opt.recommend() - centre) ** 2) < 1e-8


def test_cmaes_restarts_with_a_larger_population_and_keeps_the_better_mean():
    # a loose tolfun ends each run early; IPOP doubles the population at each restart
    cfg = CMAESConfig(restarts="ipop", tolfun=1e-2, noise_handling="none", popsize=6)
    f = sphere(np.full(4, 0.5))
    opt = CMAES(cfg, dim=4, seed=1, budget=2000)
    popsizes = set()
    for _ in range(800):
        z = opt.ask()
        opt.tell(z, f(z))
        popsizes.add(opt._es.popsize)
    assert opt._restart >= 2
    assert {6, 12, 24} <= popsizes
    # a fresh restart's mean is a random point: the recommendation is the better ended run's mean
    assert opt._best_prev is not None
    assert f(opt.recommend()) > -1e-2 > f(opt._mean())


def test_cmaes_bipop_interleaves_small_population_local_runs():
    cfg = CMAESConfig(restarts="bipop", tolfun=1e-2, noise_handling="none")
    f = sphere(np.full(4, -0.2))
    opt = CMAES(cfg, dim=4, seed=2, budget=3000)
    regimes = []
    for _ in range(1500):
        z = opt.ask()
        opt.tell(z, f(z))
        if not regimes or regimes[-1] != opt._regime:
            regimes.append(opt._regime)
    assert "small" in regimes and "large" in regimes


def test_cmaes_uncertainty_handling_averages_more_episodes_when_noise_dominates():
    cfg = CMAESConfig(noise_handling="uh", restarts="none", noise_max_evals=4)
    # noise far larger than the differences the population sees
    opt = CMAES(cfg, dim=4, seed=3, budget=800)
    drive(opt, noisy(sphere(np.zeros(4)), sd=5.0, seed=3), 400)
    assert opt._noise.evaluations > 1
    clean = CMAES(cfg, dim=4, seed=3, budget=800)
    drive(clean, sphere(np.zeros(4)), 400)
    assert clean._noise.evaluations == 1
    assert clean._uh_gap == cfg.noise_max_gap  # a clean ranking spaces the measurements out


def test_cmaes_reevaluates_exactly_the_points_of_its_generation():
    cfg = CMAESConfig(noise_handling="uh", restarts="none", popsize=6)
    opt = CMAES(cfg, dim=3, seed=4, budget=100)
    f = sphere(np.zeros(3))
    generation = [opt.ask() for _ in range(1)]
    opt.tell(generation[0], f(generation[0]))
    for _ in range(5):
        z = opt.ask()
        generation.append(z)
        opt.tell(z, f(z))
    # the first generation is measured: its re-evaluations come next, each one of its points
    for _ in range(len(opt._reeval_idx)):
        z = opt.ask()
        assert any(np.array_equal(z, g) for g in generation)
        opt.tell(z, f(z))


# ---- BO ----------------------------------------------------------------------------------------


def test_bo_starts_with_a_stratified_sobol_design():
    cfg = dataclasses.replace(FAST_BO, n_init=8)
    opt = BayesOpt(cfg, dim=6, seed=5, budget=50)
    asks = drive(opt, sphere(np.zeros(6)), 8)
    u = (asks + 1.0) / 2.0
    for j in range(6):  # 8 points of a scrambled Sobol sequence: one in each eighth of every axis
        assert sorted(np.floor(u[:, j] * 8).astype(int)) == list(range(8))


def test_bo_default_initial_design_scales_with_dimension_and_budget():
    assert BayesOpt(BOConfig(), dim=11, seed=0, budget=300).n_init == 22
    assert BayesOpt(BOConfig(), dim=29, seed=0, budget=200).n_init == 40
    assert BayesOpt(BOConfig(), dim=29, seed=0, budget=100).n_init == 30


@pytest.mark.parametrize("warp", ["none", "power", "copula"])
def test_every_outcome_warp_keeps_the_order_of_the_rewards(warp):
    opt = BayesOpt(dataclasses.replace(FAST_BO, outcome_warp=warp), dim=2, seed=0, budget=10)
    y = np.array([-900.0, -70.0, -70.0, -9.8, -0.2, -350.0, -1.5, 3.0])
    w = opt._warp(y)
    assert np.all(np.isfinite(w))
    order = np.argsort(y, kind="stable")
    assert np.all(np.diff(w[order]) >= 0) and w[1] == w[2]
    assert np.array_equal(opt._warp(np.full(4, -70.0)), np.full(4, -70.0)) or warp == "copula"


def test_bo_recommends_the_observed_point_with_the_best_posterior_mean():
    opt = BayesOpt(FAST_BO, dim=3, seed=6, budget=30)
    f = noisy(sphere(np.full(3, 0.3)), sd=0.05, seed=6)
    drive(opt, f, 8)
    rec = opt.recommend()
    observed = opt.state_dict()["U"] * 2.0 - 1.0
    assert np.min(np.max(np.abs(observed - rec), axis=1)) < 1e-12
    fitted = opt._fit()
    assert np.allclose(observed[fitted["best"]], rec)


@pytest.mark.slow
def test_bo_caps_its_training_set_at_the_points_nearest_the_trust_region_centre():
    cfg = dataclasses.replace(FAST_BO, max_train_points=6)
    opt = BayesOpt(cfg, dim=3, seed=7, budget=30)
    drive(opt, sphere(np.zeros(3)), 9)
    fitted = opt._fit()
    U = opt.state_dict()["U"]
    assert len(fitted["idx"]) == 6 < len(U)
    # the kept points are the nearest to the centre in the lengthscale metric
    w = 1.0 / np.asarray(opt._hyper_init["lengthscale"]).reshape(-1)
    d = np.sqrt((((U - opt._centre) * w) ** 2).sum(axis=1))
    assert np.max(d[fitted["idx"]]) <= np.min(np.delete(d, fitted["idx"])) + 1e-12


def test_bo_refits_its_hyperparameters_every_refit_every_episodes_and_keeps_them_between():
    cfg = dataclasses.replace(FAST_BO, refit_every=3, fresh_fit_every=3, refit_all_below=0)
    opt = BayesOpt(cfg, dim=3, seed=10, budget=40)
    f = noisy(sphere(np.full(3, 0.2)), sd=0.05, seed=10)
    drive(opt, f, opt.n_init + 1)  # the first model-based ask fits from the prior's mode
    kept = refitted = 0
    for _ in range(7):
        n = len(opt._Y)
        before = {k: v.copy() for k, v in opt._hyper_init.items()}
        z = opt.ask()
        after = opt._fit()["hyper"]
        same = all(np.array_equal(before[k], after[k]) for k in before)
        if n % cfg.refit_every == 0:
            assert not same
            refitted += 1
        else:
            assert same
            kept += 1
        opt.tell(z, f(z))
    assert kept and refitted


def test_bo_asks_what_botorchs_own_candidate_generation_asks(monkeypatch):
    """The ask's shortcuts around BoTorch (no fixed features handed to the L-BFGS-B as None
    rather than an empty dict; the raw samples scored in chunks) leave every asked point as it
    was, bit for bit."""
    from botorch.generation.gen import gen_candidates_scipy  # noqa: PLC0415 (heavy)

    import flaplab.optim.bo as bo  # noqa: PLC0415 (the module whose helpers are swapped)

    # more raw samples than one chunk, and not a multiple of it
    cfg = dataclasses.replace(FAST_BO, raw_samples=2 * bo._RAW_BATCH + 7)

    def asks() -> np.ndarray:
        opt = BayesOpt(cfg, dim=4, seed=11, budget=30)
        return drive(opt, noisy(sphere(np.full(4, 0.3)), sd=0.05, seed=11), opt.n_init + 6)

    ours = asks()
    calls = []

    def botorchs(*args, **kwargs):
        calls.append(kwargs["fixed_features"])
        return gen_candidates_scipy(*args, **kwargs)

    monkeypatch.setattr(bo, "_gen_candidates", botorchs)
    monkeypatch.setattr(bo, "_RAW_BATCH", None)  # BoTorch's default: all raw samples at once
    theirs = asks()
    assert calls == [{}] * 6  # BoTorch's own path: an empty dict, fix_features on every call
    np.testing.assert_array_equal(ours, theirs)


@pytest.mark.parametrize("field", ["refit_every", "fresh_fit_every", "acq_maxiter"])
def test_bo_refuses_a_schedule_or_budget_below_one(field):
    with pytest.raises(FlaplabError, match=f"{field} must be >= 1"):
        BOConfig(**{field: 0})


def test_bo_trust_region_shrinks_after_failures_and_restarts_below_its_minimum():
    cfg = dataclasses.replace(FAST_BO, tr_failure_tol=1, tr_length_min=0.1, tr_length_init=0.4)
    opt = BayesOpt(cfg, dim=2, seed=8, budget=40)
    lengths = []
    fitted = {"best": 0}
    for n in range(opt.n_init + 1, opt.n_init + 6):  # the newest point is never the best: failures
        opt._update_trust_region(n, fitted)
        lengths.append(opt._tr["length"])
    assert lengths[:2] == [0.2, 0.4] or lengths[0] == 0.2
    assert opt._tr["restarts"] >= 1
    fitted = {"best": opt.n_init + 9}
    for n in range(opt.n_init + 10, opt.n_init + 10 + cfg.tr_success_tol):
        fitted = {"best": n - 1}
        opt._update_trust_region(n, fitted)
    assert opt._tr["length"] == min(2 * lengths[-1], cfg.tr_length_max)


@pytest.mark.slow
def test_bo_finds_a_sphere_optimum_faster_than_random_search():
    centre = np.array([0.4, -0.3, 0.2])
    f = sphere(centre)
    opt = BayesOpt(FAST_BO, dim=3, seed=9, budget=14)
    drive(opt, f, 14)
    rng = np.random.default_rng(9)
    best_random = max(f(rng.uniform(-1, 1, 3)) for _ in range(14))
    assert f(opt.recommend()) > best_random
    assert f(opt.recommend()) > -0.05


# ---- the square-wave objective (report 5.3.1, table 5.1) --------------------------------------


@pytest.fixture(scope="module")
def square():
    exp = load_experiment("square_fixed")
    return exp, ShapeEvaluator(exp), exp.reward.optimum_reward(exp.action.q1.harmonics)


@pytest.mark.slow
def test_cmaes_reaches_the_square_waves_exact_optimum(square):
    exp, ev, optimum = square
    opt = CMAES(CMAESConfig(), dim=exp.action.dim, seed=0, budget=1200)
    drive(opt, lambda z: ev(z).reward, 1200)
    assert ev(opt.recommend()).reward >= optimum / 0.999  # within 0.1 % of the optimal error


@pytest.mark.slow
def test_bo_closes_most_of_the_square_wave_gap_in_a_few_dozen_episodes(square):
    exp, ev, optimum = square
    rng = np.random.default_rng(0)
    random_median = float(np.median([ev(exp.action.sample(rng)).reward for _ in range(200)]))
    opt = BayesOpt(dataclasses.replace(FAST_BO, n_init=12), dim=exp.action.dim, seed=0, budget=22)
    drive(opt, lambda z: ev(z).reward, 22)
    reward = ev(opt.recommend()).reward
    best_random = max(ev(exp.action.sample(rng)).reward for _ in range(22))
    assert reward > best_random
    assert (reward - random_median) / (optimum - random_median) > 0.8
