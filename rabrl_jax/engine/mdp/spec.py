"""The types that cross ``jit`` in every solve: the array part of a grid (:class:`Dynamics`),
its static description (:class:`SolveSpec`), a solve's result (:class:`ValueResult`), and the
finite stand-ins for ``-inf`` (§1-2)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

NEG = -1e30
"""Finite stand-in for ``-inf`` inside the solver (unreachable cells, unavailable moves)."""

REACH = NEG / 2
"""A solver value below this is unreachable."""

CAP_MARGIN = 500
"""Sweeps added to ``cap_factor * longest shortest path`` in the derived iteration cap."""


class Dynamics(NamedTuple):
    """Array part of a grid MDP, as it crosses ``jit`` (a pytree).

    Attributes:
      features: ``[H, W, D]`` terrain features.
      passable: ``[H, W]`` bool.
      available: ``[A, H, W]`` bool, move ``a`` is available in cell ``s``.
      num_available: ``[H, W]`` number of available moves.
    """

    features: jax.Array
    passable: jax.Array
    available: jax.Array
    num_available: jax.Array


class SolveSpec(NamedTuple):
    """The static (hashable) description of a solve: moves, slip, discount, horizon, tolerance, cap.

    It is a static argument of the jitted kernels, and the sweep store digests its fields.
    ``max_iters`` is the fixed cap (also used by the forward pass); ``cap_factor > 0`` asks the
    solver for the cap derived from the map instead (``cap_factor * longest shortest path +
    CAP_MARGIN``). ``method`` is :attr:`SolverOptions.method`.
    """

    offsets: tuple[tuple[int, int], ...]
    slip: float
    discount: float
    horizon: int | None
    tol: float
    max_iters: int
    method: str = "auto"
    cap_factor: float = 0.0


class ValueResult(NamedTuple):
    """Soft value iteration output for one goal.

    Attributes:
      values: ``[H, W]`` soft values (``NEG`` where the goal cannot be reached).
      converged: bool scalar: the estimated remaining error is below ``tol`` on every reachable
        cell, and every reachable cell has been reached.
      num_iters: int scalar, soft sweeps done (linear-domain or log-space; for the line solver,
        row scans, each updating every cell once).
      error: scalar, the estimated remaining relative error ``max |V - V*| / max(1, |V|)``
        (``inf`` when it could not be estimated, e.g. before every cell was reached).
    """

    values: jax.Array
    converged: jax.Array
    num_iters: jax.Array
    error: jax.Array


FORWARD_TOL_FACTOR = 0.1
"""The forward pass stops at ``FORWARD_TOL_FACTOR * tol`` of its initial mass (§2)."""


def solve_tol(st: SolveSpec):
    """The solvers' tolerance: ``st.tol`` (a number or a traced scalar), or the first entry
    of a traced pair (:func:`tol_argument`)."""
    return st.tol[0] if jnp.ndim(st.tol) == 1 else st.tol


def forward_tol(st: SolveSpec):
    """The forward pass's tolerance: ``FORWARD_TOL_FACTOR * st.tol``, or the second entry of a
    traced pair (:func:`tol_argument`)."""
    return st.tol[1] if jnp.ndim(st.tol) == 1 else st.tol * FORWARD_TOL_FACTOR


def tol_argument(st: SolveSpec, dtype) -> np.ndarray:
    """``[2]`` ``(tol, FORWARD_TOL_FACTOR * tol)`` in ``dtype``, the tolerances as a jitted
    function's argument: ``st._replace(tol=argument)`` inside the trace compares with the
    numbers the Python float ``st.tol`` gives (each rounded once to ``dtype``), and one
    program serves every tolerance (:func:`static_spec`)."""
    return np.asarray([st.tol, st.tol * FORWARD_TOL_FACTOR], dtype)


def static_spec(st: SolveSpec) -> SolveSpec:
    """``st`` as a program taking its tolerance as an argument is keyed: ``tol`` set to 0."""
    return st._replace(tol=0.0)
