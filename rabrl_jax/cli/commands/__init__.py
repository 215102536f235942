"""Subcommands of the ``rabrl`` CLI, one module each (see :mod:`rabrl_jax.cli`)."""
