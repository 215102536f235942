"""The maximum-entropy IRL baseline (§6).

Gradient ascent (optax) on the log-likelihood of the demonstrations under the same
demonstrator model as RABRL (§2, (3.6)-(3.9)), starting from zeros. The gradient is the
feature-matching expression ``beta * sum_i (phi(xi_i) - E[phi | s_1^i])`` (3.8), computed by
``jax.grad`` of :func:`rabrl_jax.log_likelihood` (a custom VJP). A feature never seen in
training has zero gradient and keeps its initial value: this is why the baseline drives through
terrain it has never seen.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.mdp import (
    GridMDP,
    as_demo_list,
    demo_arrays,
    demo_log_likelihood_result,
    device_array,
    pad_demo_arrays,
    reward_map,
)
from rabrl_jax.engine.mdp.evaluate import warn_precision, warn_unconverged
from rabrl_jax.engine.mdp.spec import static_spec, tol_argument

__all__ = ["maxent_irl", "DEFAULT_LEARNING_RATE"]

DEFAULT_LEARNING_RATE = 0.05
"""Adam step size of the default optimizer."""


def maxent_irl(
    mdp: GridMDP,
    demos,
    *,
    beta: float,
    step_cost: float,
    optimizer=None,
    num_steps: int = 200,
    init=None,
    bounds: tuple[float, float] | None = None,
) -> np.ndarray:
    """Maximum-entropy IRL weights by gradient ascent (§6).

    Args:
      mdp: the grid.
      demos: a :class:`rabrl_jax.Demonstration` or a sequence of them.
      beta: demonstrator confidence (as for RABRL).
      step_cost: the step cost ``c`` (use the same as RABRL's, e.g.
        :func:`rabrl_jax.default_step_cost`). The weights must stay below the convergence
        bound ``beta * w . phi < c - log |A|``; see ``bounds``.
      optimizer: an ``optax.GradientTransformation``; ``None`` is Adam with step size
        :data:`DEFAULT_LEARNING_RATE`. Ascent: the optimizer minimises ``-log P(D | w)``.
      num_steps: number of gradient steps (``>= 0``).
      init: ``[D]`` initial weights; ``None`` is zeros (§6).
      bounds: optional ``(low, high)``: weights are clipped into this box after each step
        (projected gradient ascent), e.g. ``(min(W), max(W))`` to learn in the same range as
        the discrete reward space and to keep value iteration convergent.

    With the default optimizer, the ascent ends before ``num_steps`` once it has reached a
    fixed point of projected Adam, which every later step would return unchanged (the same
    weights as running all ``num_steps``; :func:`_at_fixed_point`).

    Returns:
      ``[D]`` float64 weights.

    Raises:
      ValueError: on bad arguments, a ``step_cost`` at or below the convergence bound at
        ``init``, or a non-finite log-likelihood during the ascent (the soft values diverged:
        raise ``step_cost`` or set ``bounds``).
    """
    demos = as_demo_list(demos)
    for i, d in enumerate(demos):
        mdp.validate(d, i)
    if int(num_steps) != num_steps or num_steps < 0:
        raise ValueError(f"num_steps must be a non-negative integer, got {num_steps!r}")
    if not (math.isfinite(float(beta)) and float(beta) >= 0):
        raise ValueError(f"beta must be a finite number >= 0, got {beta!r}")
    if step_cost is None or not math.isfinite(float(step_cost)):
        raise ValueError(f"step_cost must be a finite number, got {step_cost!r}")
    D = mdp.num_features
    w0 = np.zeros(D) if init is None else np.asarray(init, dtype=np.float64)
    if w0.shape != (D,):
        raise ValueError(f"init must have shape [D] = [{D}], got {w0.shape}")
    if not np.all(np.isfinite(w0)):
        raise ValueError("init contains NaN or inf")
    box = None
    if bounds is not None:
        lo, hi = box = tuple(float(v) for v in bounds)
        if not (lo < hi):
            raise ValueError(f"bounds must be (low, high) with low < high, got {bounds!r}")
        w0 = np.clip(w0, lo, hi)
    _check_convergent(mdp, float(beta), float(step_cost), w0)
    opt = _default_optimizer() if optimizer is None else optimizer
    step = _ascent_step(mdp, demos, opt, float(beta), float(step_cost), box)
    w = jnp.asarray(w0, mdp.dtype)
    state = opt.init(w)
    fixed = False
    for t in range(int(num_steps)):
        w_new, state_new, value, grad, checks = step(w, state)
        if not bool(jnp.isfinite(value)):
            raise ValueError(
                f"maxent IRL: the log-likelihood became non-finite at step {t} (weights "
                f"{np.asarray(w).round(3).tolist()}): the soft values diverged; raise step_cost "
                f"or set bounds"
            )
        fixed = optimizer is None and _at_fixed_point(w, w_new, grad, state_new[0].mu, box)
        if fixed:  # w_new == w: ``checks`` (the solves at w) are those of the final weights
            break
        w, state = w_new, state_new
    if not fixed:  # the final weights were not solved at yet: one more step, discarded
        checks = step(w, state)[4]
    # the solves ran inside the jitted ascent: their convergence and precision at the end,
    # from the same program (no second one compiled to check them)
    checks = jax.device_get(checks)
    what = "maxent_irl (final weights)"
    warn_unconverged(checks.converged, checks.error, mdp.static().tol, what, stacklevel=2)
    warn_precision(checks.rounding, checks.log_likelihood, mdp.dtype, what, stacklevel=2)
    return np.asarray(w, dtype=np.float64)


def _check_convergent(mdp, beta: float, step_cost: float, w0: np.ndarray) -> None:
    """Refuse a step cost at or below the convergence bound ``beta max_s w . phi(s) + log|A|``
    (§2) at the initial weights: the ascent then only walks to the edge of convergence, and its
    weights say nothing about the demonstrations (step_cost 0.1 on a one-hot map gave
    [-6.93, -6.92, 0], no warning)."""
    phi = np.asarray(mdp.features_np[mdp.passable_np], np.float64)
    bound = beta * float(np.max(phi @ w0)) + math.log(mdp.num_actions)
    if step_cost <= bound:
        raise ValueError(
            f"maxent_irl: step_cost {step_cost:g} is at or below the convergence bound "
            f"beta * max_s w.phi(s) + log|A| = {bound:.4g} at the initial weights "
            f"{np.round(w0, 3).tolist()} (§2): the soft values diverge there; use "
            "rabrl_jax.default_step_cost(mdp, values, beta) with bounds (min, max) of values"
        )


@functools.cache
def _default_optimizer():
    """Adam with :data:`DEFAULT_LEARNING_RATE`, one object for every call, so that the jitted
    step (keyed by the optimizer) compiles once per map bucket and demonstration pack."""
    import optax

    return optax.adam(DEFAULT_LEARNING_RATE)


def _ascent_step(mdp: GridMDP, demos, opt, beta: float, c: float, bounds):
    """The step ``(w, state) -> (w', state', -log P(D | w), gradient, diagnostics)`` of
    :func:`_step_jit` on this map and these demonstrations: one compiled program per map
    bucket, demonstration pack, solver and optimizer; the weights' box (or none), ``beta``,
    ``c`` and the tolerance are arguments (a new value compiles nothing)."""
    arrays = pad_demo_arrays(demo_arrays(mdp, demos, on_device=False))
    st = mdp.solve_spec(mdp.static())
    tol, key = device_array(tol_argument(st, mdp.dtype)), static_spec(st)
    dyn = mdp.solve_dynamics
    box = jnp.asarray((-np.inf, np.inf) if bounds is None else bounds, mdp.dtype)
    b = jnp.asarray(beta, mdp.dtype)

    try:
        hash(opt)
    except TypeError:  # cannot key a compiled program: compiled for this call, as a closure
        once = jax.jit(functools.partial(_step, st=key, opt=opt))
        return lambda w, state: once(w, state, b, c, tol, arrays, dyn, box)
    return lambda w, state: _step_jit(w, state, b, c, tol, arrays, dyn, box, key, opt)


def _step(w, state, beta, c, tol, arrays, dyn, box, st, opt):
    """One (projected) optimizer step on ``-log P(D | w)`` (3.6), whose gradient is feature
    matching (3.8); the diagnostics are the :class:`LikelihoodResult` of the solves at ``w``
    (values dropped). ``box``: ``[2]`` ``(low, high)`` of the projection (``(-inf, inf)``
    without bounds: one program for both)."""
    import optax

    st = st._replace(tol=tol)

    def loss(wv):
        r = reward_map(dyn.features, beta * wv, c)
        res = demo_log_likelihood_result(r, arrays, dyn, st)
        return -jnp.sum(res.log_likelihood), res._replace(values=jnp.zeros(()))

    (value, checks), grad = jax.value_and_grad(loss, has_aux=True)(w)
    updates, state = opt.update(grad, state, w)
    w = optax.apply_updates(w, updates)
    w = jnp.clip(w, box[0], box[1])  # the identity for the box (-inf, inf) of no bounds
    return w, state, value, grad, checks


_step_jit = jax.jit(_step, static_argnums=(8, 9))


def _at_fixed_point(w, w_new, grad, mu, bounds) -> bool:
    """Whether projected Adam has reached a fixed point: every later step returns ``w_new``.

    Adam moves each weight by ``-lr * m_hat / (sqrt(v_hat) + eps)``, of the sign of ``-mu``,
    and its first moment is updated as ``mu <- b1 mu + (1 - b1) g``. When a step left the
    weights unchanged (``w_new == w``, so the next gradient ``g`` is this one), and each weight
    either has ``g == mu == 0`` (it never moves again) or sits on a bound with ``g`` and ``mu``
    both pushing it outwards (``mu`` keeps that sign, every update is clipped back), then
    every later step gives the same weights, gradient and sign of ``mu``, by induction.

    Args:
      w, w_new: ``[D]`` weights before and after the step.
      grad: ``[D]`` gradient of the loss ``-log P(D | w)`` at ``w``.
      mu: ``[D]`` Adam's first moment after the step.
      bounds: ``(low, high)`` of the projection, or ``None``.
    """
    w, w_new, g, m = (np.asarray(a) for a in (w, w_new, grad, mu))
    if not np.array_equal(w, w_new):
        return False
    still = (g == 0) & (m == 0)
    if bounds is not None:
        lo, hi = (np.asarray(b, w.dtype) for b in bounds)
        still |= (w == hi) & (g <= 0) & (m <= 0)  # ascent pushes up, clipped to high
        still |= (w == lo) & (g >= 0) & (m >= 0)  # pushes down, clipped to low
    return bool(np.all(still))
