"""Guards of the exact posterior: refuse, before or right after the solve, what would give a
confident wrong answer (§2, 4).

- :func:`check_step_cost`: with ``discount = 1`` soft value iteration converges only when every
  step has negative soft value, ``c > beta max_s w . phi(s) + log|A|`` (§2).
- :func:`check_reward_scale`: rewards so large that the solver's rounding swamps the
  likelihood (features of magnitude ``1e30``).
- :func:`check_normalised`: a posterior that does not sum to one after normalisation.

Limits on memory and time are in :mod:`rabrl_jax.engine.budget`.

Each raises a ``ValueError`` that names the cause, the numbers and what to change.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "MAX_REWARD_SCALE",
    "check_normalised",
    "check_reward_scale",
    "check_step_cost",
]

MAX_REWARD_SCALE = 1e6
"""Largest ``beta * max_s |w . phi(s)|`` accepted. Soft value iteration accumulates rewards
along paths of hundreds of steps; at this scale float32 (7 significant digits) already
resolves the log-likelihood only to a few nats, and far above it the posterior is rounding
noise. Features are meant to be of order 1 (§1)."""


def _fmt(w) -> str:
    return "[" + ", ".join(f"{float(v):g}" for v in w) + "]"


def _worst_vector(phi: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, float]:
    """``(w [D], max_s w . phi(s))`` of the weight vector in ``W^D`` with the largest reward."""
    best = np.maximum(phi * values.max(), phi * values.min())  # [S, D]
    s = int(np.argmax(best.sum(-1)))
    w = np.where(phi[s] >= 0, values.max(), values.min())
    return w, float(best[s].sum())


def check_step_cost(mdp, space, betas, step_cost: float, st, default: float) -> None:
    """Refuse a step cost below the convergence bound (§2).

    With ``discount = 1`` and no finite horizon, soft value iteration is only guaranteed to
    converge when

    .. math:: c > \\beta \\max_{s} w \\cdot \\phi(s) + \\log |A|

    for every weight vector ``w`` of the space and every ``beta``; otherwise the values of a
    cycle through high-reward cells grow without bound and the "posterior" is an artefact.

    Args:
      mdp: the grid.
      space: the :class:`rabrl_jax.RewardSpace`.
      betas: ``[B]`` float64.
      step_cost: ``c``.
      st: the solver's :class:`rabrl_jax.engine.mdp.SolveSpec`.
      default: the default step cost, for the message.

    Raises:
      ValueError: naming the bound, the default, how many weight vectors break it and the
        worst one.
    """
    if st.discount < 1.0 or st.horizon is not None:
        return
    phi = np.asarray(mdp.features_np[mdp.passable_np], np.float64)
    if phi.size == 0:
        return
    values = np.asarray(space.values, np.float64)
    w, r = _worst_vector(phi, values)
    b = float(np.max(betas)) if r >= 0 else float(np.min(betas))
    log_a = math.log(mdp.num_actions)
    bound = b * r + log_a
    if step_cost > bound:
        return
    count = ""
    uniq = np.unique(phi, axis=0)
    if space.size * uniq.shape[0] <= 5e7:
        m = np.max(space.weights @ uniq.T, axis=1)  # [N] max_s w . phi(s)
        bm = np.where(m >= 0, np.max(betas) * m, np.min(betas) * m)
        n_bad = int(np.sum(bm + log_a >= step_cost))
        count = f"{n_bad} of the {space.size} weight vectors break it, the worst "
    raise ValueError(
        f"step_cost {step_cost:g} is below the convergence bound: with discount 1 soft value "
        f"iteration needs c > beta * max_s w.phi(s) + log|A| = {bound:.4g} (§2); "
        f"{count or 'the worst weight vector is '}w = {_fmt(w)} at beta = {b:g}; "
        f"the default step cost is {default:.4g} (step_cost=None), or use fewer/lower values"
    )


def check_reward_scale(mdp, space, betas) -> None:
    """Refuse rewards beyond :data:`MAX_REWARD_SCALE` before solving.

    Raises:
      ValueError: naming the features' magnitude and ``beta``.
    """
    phi = np.asarray(mdp.features_np[mdp.passable_np], np.float64)
    if phi.size == 0:
        return
    fmax = float(np.max(np.abs(phi)))
    scale = (
        float(np.max(betas))
        * float(np.max(np.abs(space.values)))
        * float(np.max(np.abs(phi).sum(-1)))
    )
    if scale > MAX_REWARD_SCALE:
        raise ValueError(
            f"rewards of magnitude {scale:.3g} (beta up to {float(np.max(betas)):g}, |W| up to "
            f"{float(np.max(np.abs(space.values))):g}, features up to {fmax:.3g}) are beyond "
            f"{MAX_REWARD_SCALE:g}: soft value iteration in {mdp.dtype} cannot resolve the "
            "likelihood; scale the features to about [0, 1] or lower beta"
        )


def check_normalised(log_prob: np.ndarray, total_ll: np.ndarray, betas) -> None:
    """Refuse a posterior that does not sum to one (or holds NaN/inf) after normalisation.

    Args:
      log_prob: ``[B, N]`` normalised log-posterior.
      total_ll: ``[B, N]`` log-likelihoods.

    Raises:
      ValueError: naming the cause (the log-likelihoods' magnitude, the features, ``beta``).
    """
    with np.errstate(over="ignore", invalid="ignore"):
        sums = np.exp(log_prob).sum(-1)
    finite = np.isfinite(total_ll)
    if np.all(np.isfinite(sums)) and np.allclose(sums, 1.0, rtol=0, atol=1e-6):
        if not np.any(np.isposinf(total_ll)) and not np.any(total_ll[finite] > 1e-3):
            return
    big = float(np.max(np.abs(total_ll[finite]))) if finite.any() else float("nan")
    raise ValueError(
        "the likelihood cannot be normalised (posterior sums to "
        f"{', '.join(f'{s:.6g}' for s in np.atleast_1d(sums)[:4])}; log-likelihoods up to "
        f"{big:.3g} in magnitude): the rewards beta * w.phi are too large for the solver's "
        f"precision (beta up to {float(np.max(betas)):g}); scale the features to about [0, 1] "
        "or lower beta"
    )
