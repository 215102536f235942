"""``python -m rabrl_jax.experiments.pipeline``."""

import sys

from rabrl_jax.experiments.pipeline.main import main

sys.exit(main())
