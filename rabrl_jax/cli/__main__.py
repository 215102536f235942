"""``python -m rabrl_jax.cli``: the ``rabrl`` command."""

import sys

from rabrl_jax.cli import main

sys.exit(main())
