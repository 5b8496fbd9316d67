"""`python -m snac_jax`: the training command, as `snac-train` and `experiments/run.py`."""

import sys

from snac_jax.cli import main

sys.exit(main())
