"""Bit-equality across programs of different shapes, as the default test run can check it.

The programs users run (XLA's default CPU emitters, which CI's ``RABRL_JAX_TEST_OPTIMIZED=1``
run keeps) give a padded bucket and the unpadded map, or a sharded and an unsharded sweep, the
same numbers to the last bit. The default test run compiles with XLA:CPU's elemental emitters
(``--xla_cpu_use_fusion_emitters=false``, tests/conftest.py: about half the compile time),
which may round a reduction differently in programs of different shapes (by a few ulps, seen): there
the check allows a relative :data:`EPS_FACTOR` machine epsilons.
"""

from __future__ import annotations

import os

import numpy as np

FAST_EMITTERS = "--xla_cpu_use_fusion_emitters=false"

EPS_FACTOR = 16
"""Relative tolerance under the fast-compile emitters, in machine epsilons of the dtype the
programs computed in (a sum of terms each rounded 1 ulp differently: measured up to 12 eps on a
float32 log-likelihood)."""


def exact_programs() -> bool:
    """Whether this run compiles with XLA's default emitters (the programs users run)."""
    return FAST_EMITTERS not in os.environ.get("XLA_FLAGS", "")


def assert_same_numbers(actual, desired, dtype=None) -> None:
    """``actual == desired`` to the last bit on the programs users run; within
    :data:`EPS_FACTOR` epsilons of ``dtype`` (the dtype the programs computed in; default
    ``desired``'s), relative, under the default test run's emitters."""
    actual, desired = np.asarray(actual), np.asarray(desired)
    if exact_programs() or not np.issubdtype(desired.dtype, np.floating):
        np.testing.assert_array_equal(actual, desired)
        return
    rtol = EPS_FACTOR * np.finfo(dtype or desired.dtype).eps
    np.testing.assert_allclose(actual, desired, rtol=rtol, atol=0)
