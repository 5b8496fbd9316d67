"""Train one or more agents (presets) side by side: `python experiments/run.py --help`."""

import sys

from snac_jax.cli import main

if __name__ == "__main__":
  sys.exit(main())
