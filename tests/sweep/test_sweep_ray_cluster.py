"""A sweep on a Ray cluster of two nodes started here (head + one worker, both on this machine's
own address: Ray replaces a loopback address by it when a driver connects): SIL trials
run in parallel, board trials one at a time through the "board" resource, and every trial's
episodes equal those of the same sweep run serially."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")
from ray.cluster_utils import Cluster  # noqa: E402

from flaplab import cli  # noqa: E402
from flaplab.runs import RunDir  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

#: energy_sil, short, on the board (rig "board" needs --board PORT in a sweep)
ON_BOARD = """
from flaplab.experiments import load_experiment

EXPERIMENT = load_experiment("energy_sil").replace(name="energy_on_board", rig="board")
"""


@pytest.fixture(scope="module")
def cluster():
    """Head (1 CPU) and a worker node (1 CPU, the board) on this machine; the sweep connects."""
    env = {"OMP_NUM_THREADS": "1", "FLAPLAB_ROOT": str(ROOT)}
    c = Cluster(
        initialize_head=True,
        head_node_args={
            "num_cpus": 1,
            "include_dashboard": False,
            "object_store_memory": 96 * 1024 * 1024,
            "env_vars": env,
        },
    )
    c.add_node(
        num_cpus=1,
        resources={"board": 1},
        object_store_memory=96 * 1024 * 1024,
        env_vars=env,
    )
    c.wait_for_nodes()
    try:
        yield c
    finally:
        c.shutdown()


@pytest.fixture(scope="module")
def board_pty():
    """A stand-in board: the SIL served free-running on a pseudo-terminal (one session at a time,
    as a real board)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "flaplab.cli", "sil", "--seed", "5", "--free"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=dict(os.environ, FLAPLAB_ROOT=str(ROOT)),
    )
    try:
        path = proc.stdout.readline().strip()
        assert path, f"flaplab sil printed no path: {proc.stderr.read()}"
        yield path
    finally:
        proc.terminate()
        proc.wait(10)


def _episodes(run_dir: Path) -> list[tuple[list[float], float]]:
    return [(e["action"], e["reward"]) for e in RunDir.open(run_dir)[0].episodes]


def _span(run_dir: Path) -> tuple[float, float]:
    eps = RunDir.open(run_dir)[0].episodes
    t = [e["timing"] for e in eps]
    return t[0]["started_unix"], t[-1]["started_unix"] + t[-1]["wall_s"]


@pytest.mark.slow
def test_a_sweep_and_a_comparison_on_a_two_node_cluster_equal_their_serial_runs_the_board_alone(
    cluster, board_pty, tmp_path
):
    board_exp = tmp_path / "energy_on_board.py"
    board_exp.write_text(textwrap.dedent(ON_BOARD))
    grid = ["square_fixed", "energy_sil", "--optimisers", "random,cmaes", "--seeds", "2"]
    grid += ["--episodes", "12", "--no-progress"]
    assert cli.main(["sweep", *grid, "--out", str(tmp_path / "serial"), "--serial"]) == 0
    argv = ["sweep", str(board_exp), *grid, "--board", board_pty, "--address", cluster.address]
    assert cli.main([*argv, "--out", str(tmp_path / "ray")]) == 0

    sweep = json.loads((tmp_path / "ray" / "sweep.json").read_text())
    assert len(sweep["trials"]) == 3 * 2 * 2
    for exp in ("square_fixed", "energy_sil"):
        for name in ("random-s0", "random-s1", "cmaes-s0", "cmaes-s1"):
            ray_run, serial_run = tmp_path / "ray" / exp / name, tmp_path / "serial" / exp / name
            assert _episodes(ray_run) == _episodes(serial_run), f"{exp}/{name}"
            assert len(_episodes(ray_run)) == 12
    # the board trials ran on the board's node, one after the other (never two sessions at once)
    board_runs = sorted((tmp_path / "ray" / "energy_on_board").iterdir())
    assert len(board_runs) == 4
    for run_dir in board_runs:
        run, _ = RunDir.open(run_dir)
        assert run.config["rig"] == board_pty and run.state["completed"]
        assert len(run.episodes) == 12
    spans = sorted(_span(r) for r in board_runs)
    assert all(a[1] <= b[0] for a, b in zip(spans, spans[1:], strict=False))

    # flaplab compare takes the same path: its figures on the cluster equal the serial ones
    cmp = ["compare", "square_fixed", "--optimisers", "random,cmaes", "--seeds", "2"]
    cmp += ["--episodes", "20", "--no-progress"]
    assert cli.main([*cmp, "--out", str(tmp_path / "cmp-serial")]) == 0
    assert cli.main([*cmp, "--out", str(tmp_path / "cmp-ray"), "--address", cluster.address]) == 0
    serial, on_ray = (
        json.loads((tmp_path / d / "compare.json").read_text()) for d in ("cmp-serial", "cmp-ray")
    )
    assert on_ray["optimisers"].keys() == serial["optimisers"].keys()
    for name, d in serial["optimisers"].items():
        assert on_ray["optimisers"][name]["curve"] == d["curve"]
    assert on_ray["random_median"] == serial["random_median"]
