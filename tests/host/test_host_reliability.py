"""The short version of `make reliability`: a run over a link that drops and corrupts bytes
completes with every episode's outcome equal to the same run's on a perfect link."""

from __future__ import annotations

import pytest

from flaplab.action import ActionSpace, AxisSpec
from flaplab.experiments import load_experiment
from flaplab.optim.random_search import RandomSearchConfig
from flaplab.runs import outcome_fields, read_episodes
from flaplab.train import start_run

EXP = load_experiment("energy_sil").replace(
    name="reliability_short",
    action=ActionSpace(
        q1=AxisSpec(3, 40.0, 0.0, 180.0), q2=AxisSpec(2, 20.0, 20.0, 90.0), frequency_hz=1.0
    ),
    episodes=12,
    optimiser="random",
    optimiser_config=RandomSearchConfig(),
)


def _run(tmp_path, name: str, faults: str) -> list[dict]:
    exp = EXP.replace(sil_options=EXP.sil_options + faults)
    run = start_run(exp, rig="sil", seed=3, run_dir=tmp_path / name, progress=False)
    return read_episodes(run / "episodes.jsonl").records


@pytest.mark.slow
def test_a_run_over_a_lossy_link_gives_every_result_of_the_run_over_a_perfect_one(tmp_path):
    clean = _run(tmp_path, "clean", "")
    lossy = _run(tmp_path, "lossy", "&drop=0.002&corrupt=0.002")
    assert len(lossy) == len(clean) == EXP.episodes
    assert sum(r["result"] is not None for r in clean) >= 6, "the test needs executed episodes"
    assert [outcome_fields(r) for r in lossy] == [outcome_fields(r) for r in clean]
    retries = sum(r["recovery"]["retries"] for r in lossy if "recovery" in r)
    assert retries > 0  # the faults did reach the link
    assert all(r.get("fault") is None for r in lossy)  # no WATCHDOG scored as the action's
