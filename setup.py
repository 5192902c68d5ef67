"""The package build's one extra step (everything else is in pyproject.toml): a wheel of flaplab
carries what an installed flaplab needs without its checkout,

    flaplab/protocol/messages.toml       the protocol schema (read at import; protocol/ is its
                                         one source in the repository)
    flaplab_sim/sil/libflaplab_sil.so    the SIL library, built here by `make sil-lib` (g++)
    flaplab/libflaplab_validator.so      the firmware core's trajectory validator, with which the
                                         host decides out of bounds (`make validator-lib`)
    flaplab/rl/libflaplab_adam.so        DDPG's one-pass Adam step (`make adam-lib`)

An editable install (`make setup`) builds and reads the libraries from the checkout instead. The
wheel is platform-specific because of the libraries."""

import shutil
import subprocess
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.build_py import build_py

ROOT = Path(__file__).resolve().parent


class BuildPyWithNative(build_py):
    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):
            return
        subprocess.run(
            ["make", "-s", "-C", str(ROOT), "sil-lib", "validator-lib", "adam-lib"], check=True
        )
        out = Path(self.build_lib)
        shutil.copy2(ROOT / "build" / "sil" / "libflaplab_sil.so", out / "flaplab_sim" / "sil")
        shutil.copy2(ROOT / "build" / "host" / "libflaplab_validator.so", out / "flaplab")
        shutil.copy2(ROOT / "build" / "host" / "libflaplab_adam.so", out / "flaplab" / "rl")
        shutil.copy2(ROOT / "protocol" / "messages.toml", out / "flaplab" / "protocol")


class NativeDistribution(Distribution):
    def has_ext_modules(self):
        return True


setup(cmdclass={"build_py": BuildPyWithNative}, distclass=NativeDistribution)
