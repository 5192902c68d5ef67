"""flaplab installs like a package: `pip install .` (here into a directory of its own, with the
dependencies of this environment) and then `flaplab train demo_energy` runs outside the
checkout, without FLAPLAB_ROOT: the experiments, the protocol schema and the SIL library come
with the package; `python -m flaplab` and `--version` work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import flaplab

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation"]
        + ["--target", str(target), str(ROOT)],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    env = {k: v for k, v in os.environ.items() if k != "FLAPLAB_ROOT"}
    env["PYTHONPATH"] = str(target)
    return target, env


def _flaplab(installed, cwd, *args):
    _, env = installed
    return subprocess.run(
        [sys.executable, "-m", "flaplab", *args], cwd=cwd, env=env, capture_output=True, text=True
    )


@pytest.mark.slow
def test_an_installed_flaplab_trains_the_demo_outside_the_checkout(installed, tmp_path):
    target, env = installed
    where = subprocess.run(
        [sys.executable, "-c", "import flaplab, flaplab_sim; print(flaplab.__file__)"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert Path(where.stdout.strip()).is_relative_to(target)  # not the checkout's
    version = _flaplab(installed, tmp_path, "--version")
    assert version.returncode == 0 and version.stdout.strip() == f"flaplab {flaplab.__version__}"
    listed = _flaplab(installed, tmp_path, "train", "--list")
    assert listed.returncode == 0 and "demo_energy" in listed.stdout
    train = _flaplab(
        installed, tmp_path, "train", "demo_energy", "--episodes", "3", "--no-progress"
    )
    assert train.returncode == 0, train.stderr[-3000:]
    (run_dir,) = (tmp_path / "runs").iterdir()  # runs go to ./runs without a checkout
    lines = (run_dir / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(line)["episode"] for line in lines] == [0, 1, 2]
    config = json.loads((run_dir / "config.json").read_text())
    assert config["rig"].startswith("sil://") and config["experiment"]["name"] == "demo_energy"
    versions = json.loads((run_dir / "versions.json").read_text())
    assert versions["software"]["git_commit"] is None  # no checkout, no commit to record
    assert versions["sessions"][0]["hello"]["device_kind"] == "SIL"


def test_flaplab_dash_m_and_version_name_the_package_version(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "flaplab", "--version"], capture_output=True, text=True
    )
    assert proc.returncode == 0 and proc.stdout.strip() == f"flaplab {flaplab.__version__}"
    helped = subprocess.run(
        [sys.executable, "-m", "flaplab", "--help"], capture_output=True, text=True
    )
    assert helped.returncode == 0 and "sweep" in helped.stdout and "summary" in helped.stdout
