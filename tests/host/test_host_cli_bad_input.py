"""Bad input to the CLI: one clear line on stderr, exit status 2, and nothing changed on disk.

One table of cases, each a command line and what its one line must say. They run through
flaplab.cli.main in this process (the same code path as the `flaplab` script), with the working
directory and the default runs/ directory watched for any change.
"""

from __future__ import annotations

import textwrap

import pytest
from host_helpers import tree_digest

import flaplab.train
from flaplab.cli import main
from flaplab.paths import runs_dir

FILES = {
    "wrong_type.py": """
        from flaplab.experiments import load_experiment
        EXPERIMENT = load_experiment("energy_sil").replace(episodes="ten")
    """,
    "syntax_error.py": """
        from flaplab.experiments import load_experiment
        EXPERIMENT = load_experiment("energy_sil"
    """,
    "import_error.py": """
        from flaplab.no_such_module import EXPERIMENT
    """,
    "negative_seed.py": """
        from flaplab.experiments import load_experiment
        EXPERIMENT = load_experiment("energy_sil").replace(seed=-1)
    """,
    "config.json": '{"kind": "fourier"}',
}

# (id, command line, what the one line says)
CASES = [
    ("negative seed", ["train", "energy_sil", "--seed", "-1"], "--seed: a seed is an integer in"),
    ("seed not a number", ["train", "energy_sil", "--seed", "one"], "an integer is required"),
    ("zero episodes", ["train", "energy_sil", "--episodes", "0"], "--episodes: must be >= 1"),
    ("rl negative seed", ["rl", "train", "--punishment", "end", "--seed", "-1"], "a seed is"),
    (
        "wrong type",
        ["train", "wrong_type.py"],
        "line 2: experiment energy_sil: episodes must be int",
    ),
    ("syntax error", ["train", "syntax_error.py"], "line 2: syntax error"),
    ("import error", ["train", "import_error.py"], "line 1: cannot import: No module named"),
    ("seed in the file", ["train", "negative_seed.py"], "seed must be an integer in [0, 2**32)"),
    ("a .json path", ["train", "config.json"], "is not an experiment file (a .py file"),
    ("no such experiment", ["train", "no_such_experiment"], "no experiment 'no_such_experiment'"),
    ("symlink dir missing", ["sil", "--symlink", "/nonexistent/x"], "/nonexistent does not exist"),
    ("speed 0", ["sil", "--speed", "0"], "--speed: must be > 0 (--free runs without pacing)"),
    ("speed and free", ["sil", "--speed", "2", "--free"], "not allowed with argument"),
    ("noise negative", ["sil", "--noise", "-1"], "--noise: must be >= 0"),
    ("resume nothing", ["resume", "no-such-run"], "no run directory at no-such-run"),
    ("unknown command", ["trian"], "unknown command 'trian'"),
]


@pytest.fixture
def workdir(tmp_path, monkeypatch):
    for name, text in FILES.items():
        (tmp_path / name).write_text(textwrap.dedent(text).lstrip())
    monkeypatch.chdir(tmp_path)
    return tmp_path


def run_cli(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's errors exit
        return int(exc.code)


@pytest.mark.parametrize("argv, says", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line_and_changes_nothing(argv, says, workdir, capsys):
    before, runs_before = tree_digest(workdir), sorted(runs_dir().glob("*"))
    status = run_cli(argv)
    out, err = capsys.readouterr()
    assert status == 2
    assert err.count("\n") == 1 and says in err, err
    assert err.startswith("flaplab") and "Traceback" not in err
    assert out == ""
    assert tree_digest(workdir) == before and sorted(runs_dir().glob("*")) == runs_before


def test_ctrl_c_while_starting_does_not_suggest_resuming_a_run_that_was_never_made(
    workdir, capsys, monkeypatch
):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(flaplab.train, "open_evaluator", interrupted)
    status = run_cli(["train", "energy_sil", "--run", str(workdir / "never"), "--no-progress"])
    _, err = capsys.readouterr()
    assert status == 130 and err.count("\n") == 1
    assert "nothing to resume" in err and "flaplab resume" not in err
    assert not (workdir / "never").exists()
