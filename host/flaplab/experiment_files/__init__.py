"""The report's experiments, one file each (tables 5.1-5.3 and appendix A of the report), shipped
as package data. `flaplab.experiments.load_experiment(name)` executes `<name>.py` from here and
takes its EXPERIMENT; they are not imported as modules of this package. Copy one to try a
variant: `flaplab train my_variant.py`."""
