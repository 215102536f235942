"""Log-densities sampled by the MCMC drivers (§2, 4).

Each density is a hashable object ``density(data, z) -> scalar`` (the jit cache key; its array
inputs travel in ``data``, a pytree) with ``density.output(data, z)``, what is recorded per
sample. The gradient comes from ``jax.grad`` of the call, which for the IRL likelihood is the
adjoint ``custom_vjp`` of :func:`rabrl_jax.engine.mdp.demo_log_likelihood` (feature matching).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp import (
    DemoArrays,
    Dynamics,
    LikelihoodResult,
    SolveSpec,
    demo_log_likelihood_result,
    reward_map,
)

__all__ = ["BOUND_MARGIN", "IRLData", "IRLDensity", "UserDensity"]

BOUND_MARGIN = 0.05
"""Margin below the step-cost convergence bound that limits the sampler's support (§2)."""


class IRLData(NamedTuple):
    """Array inputs of the IRL log-density (a pytree).

    Attributes:
      arrays: the demonstrations as arrays (:func:`rabrl_jax.engine.mdp.demo_arrays`).
      dyn: the grid's dynamics.
      beta: demonstrator confidence (scalar).
      step_cost: ``c`` (scalar).
      prior_a, prior_b: ``[D]`` the prior's parameter vectors
        (:meth:`rabrl_jax.priors.ContinuousPrior.params`).
      phi_passable: ``[N, D]`` features of the passable cells (for the bound).
      bound: scalar; ``beta * max_s w . phi(s)`` must stay ``<= bound``.
      warm: ``None``, or ``[G, H, W]`` soft values to warm-start every solve from (§11.4;
        same fixed point, fewer sweeps), set per step by the sampler when
        :attr:`IRLDensity.warm_start` is on.
      tol: ``None`` (the tolerance of :attr:`IRLDensity.st`), or the ``[2]`` tolerances as
        an argument (:func:`rabrl_jax.engine.mdp.spec.tol_argument`), so that one compiled
        sampler serves every tolerance.
    """

    arrays: DemoArrays
    dyn: Dynamics
    beta: jax.Array
    step_cost: jax.Array
    prior_a: jax.Array
    prior_b: jax.Array
    phi_passable: jax.Array
    bound: jax.Array
    warm: jax.Array | None = None
    tol: jax.Array | None = None


@dataclasses.dataclass(frozen=True)
class IRLDensity:
    """``log p(z | demos)`` in the unconstrained space ``z``:

    .. math:: \\sum_i \\log P(\\xi_i | w(z)) + \\log p(w(z)) + \\log |dw/dz|

    (§2 likelihood, §4 prior), ``-inf`` outside the convergent region
    ``beta * max_s w . phi(s) <= bound`` when ``bounded``. Hashable (a jit cache key).

    Attributes:
      prior_type: the :class:`rabrl_jax.priors.ContinuousPrior` subclass (its static
        ``log_density``/``forward`` are used with ``data.prior_a, data.prior_b``).
      st: the solver's static configuration (its ``tol`` unused when ``data.tol`` is given).
      bounded: restrict to the convergent region (undiscounted model).
      warm_start: the sampler carries the soft values of the last position per chain and
        starts each step's solves from them (:meth:`values`, ``data.warm``).
    """

    prior_type: Any
    st: SolveSpec
    bounded: bool
    warm_start: bool = False

    def __call__(self, data: IRLData, z_chain):
        return self.evaluate(data, z_chain, data.warm)[0]

    def evaluate(self, data: IRLData, z_chain, init):
        """``(log-density, [G, H, W] soft values)`` at ``z``, the solves warm-started from
        ``init`` (``[G, H, W]`` or ``None``: cold). Differentiable in ``z`` (the adjoint
        ``custom_vjp``); the values (the next warm start) are not differentiated. The same
        log-density for any ``init`` (same fixed point, only fewer sweeps, §11.4)."""
        out, res = self._solved(data, z_chain, init)
        return out, res.values

    def checked(self, data: IRLData, z_chain):
        """``(log-density, LikelihoodResult)`` at ``z`` (cold solves): the log-density and the
        solves' diagnostics (convergence, error, rounding; ``values`` dropped), from the
        same pass, to check the chains' last positions."""
        out, res = self._solved(data, z_chain, None)
        return out, res._replace(values=jnp.zeros((), out.dtype))

    def _solved(self, data: IRLData, z_chain, init) -> tuple[jax.Array, LikelihoodResult]:
        z = z_chain.astype(data.beta.dtype)
        w, logdet = self.prior_type.forward(data.prior_a, data.prior_b, z)
        lp = self.prior_type.log_density(data.prior_a, data.prior_b, w) + logdet
        ok = jnp.isfinite(lp)
        if self.bounded:
            ok = ok & (data.beta * jnp.max(data.phi_passable @ w) <= data.bound)
        r = self._reward(data, w, ok)
        st = self.st if data.tol is None else self.st._replace(tol=data.tol)
        res = demo_log_likelihood_result(r, data.arrays, data.dyn, st, init)
        ll = jnp.sum(res.log_likelihood)
        ok = ok & jnp.isfinite(ll)
        out = jnp.where(ok, ll + jnp.where(ok, lp, 0.0), -jnp.inf)
        return out.astype(z_chain.dtype), res

    def _reward(self, data: IRLData, w, ok):
        # never run the solver outside the convergent region: evaluate at w = 0 there (safe
        # because c > log|A| is checked) and discard the value
        w_eval = jnp.where(ok, w, jnp.zeros_like(w))
        return reward_map(data.dyn.features, data.beta * w_eval, data.step_cost)

    def values(self, data: IRLData, z_chain):
        """``[G, H, W]`` soft values at ``z`` (warm-started from ``data.warm``)."""
        return self.evaluate(data, jax.lax.stop_gradient(z_chain), data.warm)[1]

    def output(self, data: IRLData, z):
        """Weights ``w [D]`` of the unconstrained ``z``."""
        z = z.astype(data.beta.dtype)
        return self.prior_type.forward(data.prior_a, data.prior_b, z)[0]


@dataclasses.dataclass(frozen=True)
class UserDensity:
    """A user log-density ``fn(w)`` evaluated in ``dtype``; hashable by ``fn`` identity."""

    fn: Any
    dtype: Any

    def __call__(self, data, z):
        return jnp.asarray(self.fn(z.astype(self.dtype))).astype(z.dtype)

    def output(self, data, z):
        return z
