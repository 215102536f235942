"""The registry of built-in scenarios, loaded by name with :func:`rabrl_jax.load_scenario`."""

from __future__ import annotations

import jax.numpy as jnp

__all__ = ["BUILTIN_SCENARIOS", "builtin_scenario"]

BUILTIN_SCENARIOS = ("village", "village-small")


def builtin_scenario(name: str, *, dtype=jnp.float32):
    """The built-in scenario ``name`` (one of :data:`BUILTIN_SCENARIOS`).

    Raises:
      ValueError: an unknown name.
    """
    if name not in BUILTIN_SCENARIOS:
        raise ValueError(
            f"unknown built-in scenario {name!r}: one of {', '.join(BUILTIN_SCENARIOS)}"
        )
    from rabrl_jax.scenarios import village  # the generator imports the planner

    return village.generate(small=name == "village-small", dtype=dtype).scenario
