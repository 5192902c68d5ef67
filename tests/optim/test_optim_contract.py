"""CMA-ES and BO keep the ask/tell contract of flaplab.optim.base (one table, both optimisers)."""

from __future__ import annotations

import numpy as np
import pytest
from optim_helpers import FAST_BO, FAST_CMAES, drive, noisy, sphere, through_torch_save

from flaplab.errors import FlaplabError
from flaplab.optim import REGISTRY
from flaplab.optim.bo import BayesOpt, BOConfig
from flaplab.optim.cmaes import CMAES, CMAESConfig

# (name, config, steps before the checkpoint, steps after)
CASES = [
    pytest.param("cmaes", FAST_CMAES, 23, 20, id="cmaes"),
    pytest.param(
        "cmaes",
        CMAESConfig(noise_handling="none", restarts="ipop", popsize=6),
        17,
        15,
        id="cmaes-ipop-no-uh",
    ),
    pytest.param("bo", FAST_BO, 7, 2, id="bo-trust-region"),
    pytest.param(
        "bo",
        BOConfig(**{**FAST_BO.__dict__, "trust_region": False, "outcome_warp": "power"}),
        7,
        2,
        id="bo-plain",
    ),
]
DIM = 5


def make(name, config, seed=3, dim=DIM, budget=60):
    _, cls = REGISTRY[name]
    return cls(config, dim=dim, seed=seed, budget=budget)


def test_the_registry_names_both_optimisers_with_their_config_classes():
    assert REGISTRY["cmaes"] == (CMAESConfig, CMAES)
    assert REGISTRY["bo"] == (BOConfig, BayesOpt)
    assert CMAESConfig.name == "cmaes" and BOConfig.name == "bo"


@pytest.mark.slow
@pytest.mark.parametrize("name,config,before,after", CASES)
def test_every_ask_and_every_recommendation_lies_in_the_box(name, config, before, after):
    # the optimum sits outside the box in most coordinates: the search presses against the bounds
    f = sphere(np.array([1.7, -2.0, 0.99, 1.0, -1.3]))
    opt = make(name, config)
    recs: list[np.ndarray] = []
    asks = drive(opt, f, before + after, recs, every=3)
    for z in list(asks) + recs:
        assert z.shape == (DIM,) and z.dtype == np.float64
        assert np.all(np.isfinite(z)) and np.all(np.abs(z) <= 1.0)


@pytest.mark.slow
@pytest.mark.parametrize("name,config,before,after", CASES)
def test_the_same_seed_gives_the_same_asks_and_another_seed_other_asks(name, config, before, after):
    f = noisy(sphere(np.full(DIM, 0.3)), 0.01)
    a = drive(make(name, config, seed=5), noisy(sphere(np.full(DIM, 0.3)), 0.01), before)
    b = drive(make(name, config, seed=5), f, before)
    c = drive(make(name, config, seed=6), noisy(sphere(np.full(DIM, 0.3)), 0.01), before)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.slow
@pytest.mark.parametrize("name,config,before,after", CASES)
def test_a_state_dict_restored_mid_run_asks_exactly_what_the_uninterrupted_run_asks(
    name, config, before, after
):
    f_ref = noisy(sphere(np.linspace(-0.5, 0.6, DIM)), 0.02, seed=1)
    f_cut = noisy(sphere(np.linspace(-0.5, 0.6, DIM)), 0.02, seed=1)
    ref = make(name, config)
    ref_asks = drive(ref, f_ref, before + after)
    ref_rec = ref.recommend()

    first = make(name, config)
    drive(first, f_cut, before)
    state = through_torch_save(first.state_dict())
    # the global numpy and torch generators must not matter (nor be disturbed by the optimiser)
    np.random.seed(12345)
    resumed = make(name, config)
    resumed.load_state_dict(state)
    rest = drive(resumed, f_cut, after)
    np.testing.assert_array_equal(rest, ref_asks[before:])
    np.testing.assert_array_equal(resumed.recommend(), ref_rec)


@pytest.mark.parametrize("name,config,before,after", CASES)
def test_asking_and_telling_out_of_turn_are_errors(name, config, before, after):
    opt = make(name, config)
    with pytest.raises(RuntimeError):
        opt.tell(np.zeros(DIM), 0.0)
    z = opt.ask()
    with pytest.raises(RuntimeError):
        opt.ask()
    for bad in (np.full(DIM, 1.5), np.full(DIM, np.nan), np.zeros(DIM + 1)):
        with pytest.raises(ValueError):
            opt.tell(bad, -1.0)
    with pytest.raises(ValueError):
        opt.tell(z, float("nan"))
    opt.tell(z, -1.0)  # the asked z and a finite reward are still accepted
    assert opt.ask().shape == (DIM,)


@pytest.mark.parametrize("name,config,before,after", CASES)
def test_telling_another_in_box_action_than_the_asked_one_is_learnt_from(
    name, config, before, after
):
    # what `flaplab resume --force` does when a replayed ask differs from the recorded action
    f = sphere(np.full(DIM, 0.25))
    opt = make(name, config)
    for _ in range(before):
        z = opt.ask()
        told = np.clip(z * 0.5 + 0.1, -1.0, 1.0)
        opt.tell(told, f(told))
    rec = opt.recommend()
    assert rec.shape == (DIM,) and np.all(np.abs(rec) <= 1.0)
    if name == "bo":
        np.testing.assert_allclose(opt.state_dict()["U"][-1] * 2.0 - 1.0, told, atol=1e-12)


@pytest.mark.parametrize("name,config,before,after", CASES)
def test_an_optimiser_does_not_touch_the_global_random_generators(name, config, before, after):
    import torch  # noqa: PLC0415 (heavy; loaded only when used)

    np.random.seed(7)
    torch.manual_seed(7)
    expected_np = np.random.random(3)
    expected_torch = torch.rand(3)
    np.random.seed(7)
    torch.manual_seed(7)
    drive(make(name, config), sphere(np.zeros(DIM)), before)
    np.testing.assert_array_equal(np.random.random(3), expected_np)
    assert torch.equal(torch.rand(3), expected_torch)


@pytest.mark.parametrize("name,config,before,after", CASES)
def test_a_state_of_another_kind_or_dimension_is_refused(name, config, before, after):
    opt = make(name, config)
    other = "bo" if name == "cmaes" else "cmaes"
    with pytest.raises(ValueError):
        opt.load_state_dict(make(other, REGISTRY[other][0]()).state_dict())
    with pytest.raises(ValueError):
        opt.load_state_dict(make(name, config, dim=DIM + 1).state_dict())


CONFIG_ERRORS = [
    (CMAESConfig, {"sigma0": 0.0}),
    (CMAESConfig, {"sigma0": float("nan")}),
    (CMAESConfig, {"x0": "corner"}),
    (CMAESConfig, {"restarts": "sometimes"}),
    (CMAESConfig, {"noise_handling": "ignore"}),
    (CMAESConfig, {"popsize": 1}),
    (BOConfig, {"n_init": 1}),
    (BOConfig, {"outcome_warp": "log"}),
    (BOConfig, {"tr_length_min": 1.0, "tr_length_init": 0.5}),
    (BOConfig, {"max_train_points": 2}),
    (BOConfig, {"raw_samples": 0}),
]


@pytest.mark.parametrize("cls,kwargs", CONFIG_ERRORS)
def test_a_bad_setting_is_a_clear_error(cls, kwargs):
    with pytest.raises(FlaplabError, match=next(iter(kwargs)).split("_")[0]):
        cls(**kwargs)
