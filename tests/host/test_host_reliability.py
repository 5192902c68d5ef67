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


def test_an_attempt_lost_to_the_link_runs_again_on_the_sil_restarted_and_scores_the_same(
    tmp_path, monkeypatch
):
    # SIL_RESTART (SPEC 8.3): the second attempt at episode 2 starts on the SIL keyed
    # (seed, 2, attempt 1), as the first would have: same result, one rerun recorded.
    from flaplab import session as S  # noqa: PLC0415

    exp = EXP.replace(episodes=4)
    clean = read_episodes(
        start_run(exp, rig="sil", seed=3, run_dir=tmp_path / "clean", progress=False)
        / "episodes.jsonl"
    ).records
    real = S.RigSession.run_episode
    calls = {"n": 0}

    def lose_the_third(self, traj, timing=None):
        calls["n"] += 1
        if calls["n"] == 3:
            real(self, traj, timing)  # it ran, but the link lost it
            raise S.LinkFault("injected: the result was lost")
        return real(self, traj, timing)

    monkeypatch.setattr(S.RigSession, "run_episode", lose_the_third)
    lost = read_episodes(
        start_run(exp, rig="sil", seed=3, run_dir=tmp_path / "lost", progress=False)
        / "episodes.jsonl"
    ).records
    ran = [r for r in clean if r["result"] is not None]
    assert len(ran) >= 3, "the test needs the third run episode"
    assert [outcome_fields(r) for r in lost] == [outcome_fields(r) for r in clean]
    third = ran[2]["episode"]
    assert [r["recovery"]["reruns"] for r in lost if r["result"] is not None] == [
        1 if r["episode"] == third else 0 for r in ran
    ]
