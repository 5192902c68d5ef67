"""The packages are layered one way: flaplab_sim (the digital rig) sits below flaplab (the host).

Each case imports modules in a fresh interpreter that has only that package's own dependencies
on its path: no site processing (so no editable-install finder), the source folders named, and
the third-party site-packages where the package needs them.
"""

from __future__ import annotations

import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SITE = sysconfig.get_paths()["purelib"]

PROBE = """
import importlib, pkgutil, sys
sys.path[:0] = {paths!r}
names = {names!r}
for name in list(names):
    mod = importlib.import_module(name)
    if {walk!r} and hasattr(mod, "__path__"):
        names += [m.name for m in pkgutil.walk_packages(mod.__path__, name + ".")]
for name in names:
    importlib.import_module(name)
bad = sorted(m for m in sys.modules if m.split(".")[0] in {forbidden!r})
assert not bad, f"imported {{bad}}"
print(len(names))
"""

# (what, source folders, needs site-packages, modules, walk subpackages, packages it must not load)
CASES = [
    ("the sim package alone", ["sim"], True, ["flaplab_sim"], True, ["flaplab"]),
    (
        "the host's protocol package without the sim package",
        ["host"],
        True,
        ["flaplab.protocol", "flaplab.protocol.schema", "flaplab.errors"],
        True,
        ["flaplab_sim"],
    ),
    (
        "the host package over the sim package",
        ["host", "sim"],
        True,
        [
            "flaplab.session",
            "flaplab.link",
            "flaplab.core_validator",
            "flaplab.cli",
            "flaplab.train",
        ],
        False,
        [],
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize("what,folders,site,names,walk,forbidden", CASES, ids=[c[0] for c in CASES])
def test_each_package_imports_with_only_its_own_dependencies(
    what, folders, site, names, walk, forbidden
):
    paths = [str(ROOT / f) for f in folders] + ([SITE] if site else [])
    code = PROBE.format(paths=paths, names=names, walk=walk, forbidden=forbidden)
    proc = subprocess.run(
        [sys.executable, "-S", "-c", code], capture_output=True, text=True, cwd="/"
    )
    assert proc.returncode == 0, f"{what}: {proc.stderr.strip().splitlines()[-1:]}"
    assert int(proc.stdout) >= len(names)


@pytest.mark.slow
def test_sil_urls_open_once_the_link_module_is_imported():
    paths = [str(ROOT / "host"), str(ROOT / "sim"), SITE]
    code = (
        f"import sys; sys.path[:0] = {paths!r}; import flaplab.link, serial; "
        "port = serial.serial_for_url('sil://?seed=1', timeout=0); port.close(); print('ok')"
    )
    proc = subprocess.run(
        [sys.executable, "-S", "-c", code], capture_output=True, text=True, cwd="/"
    )
    assert proc.stdout.strip() == "ok", proc.stderr.strip().splitlines()[-1:]
