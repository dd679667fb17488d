"""`python -m cdpr_jax.cli ...`: the same as `cdpr-jax ...`."""

import sys

from . import main

sys.exit(main())
