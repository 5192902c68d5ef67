"""Report appendix A.1 / figure A.1: ratio experiment II with a lower noise scalar, 0.1 x the
maximum parameter values instead of 0.3 ("Other hyperparameters are kept the same as in Section
5.4.3 (specifically the runs with low maximum Fourier coefficient values)")."""

import dataclasses

from flaplab.experiments import load_experiment

BASE = load_experiment("ratio_2")

EXPERIMENT = BASE.replace(
    name="a1_low_noise",
    source="report appendix A.1, figure A.1 (ratio II, noise scalar 0.1)",
    optimiser_config=dataclasses.replace(BASE.optimiser_config, noise_scalar=0.1),
)
