"""The compile counter the tests use (``tests/compiles.py``) sees a compilation: the tests that
assert ``0`` compilations would pass vacuously if JAX renamed its monitoring event."""

import os

import jax
import numpy as np
from compiles import count_compiles


def test_count_compiles_sees_a_new_program_and_not_a_known_one():
    # a constant drawn for this run: a program no persistent cache can hold
    c = float(int.from_bytes(os.urandom(4), "little")) + 0.5
    f = jax.jit(lambda x: x * c + 1.0)
    with count_compiles() as n:
        f(np.ones(3, np.float32)).block_until_ready()
    assert n[0] == 1
    with count_compiles() as n:
        f(np.zeros(3, np.float32)).block_until_ready()
    assert n[0] == 0
