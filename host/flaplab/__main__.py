"""`python -m flaplab ...` is the `flaplab` command."""

import sys

from .cli import main

sys.exit(main())
