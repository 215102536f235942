"""Ranking yes/no questions to the operator by their exact expected information gain (§11.2).

The answer ``A`` to a question ``q`` depends on ``w`` only (:mod:`rabrl_jax.engine.questions`:
``P(yes | w) = 1 - epsilon`` if ``q(w)`` holds, ``epsilon`` otherwise), so the expected
information gain about the features ``F`` of interest is a sum over the posterior, no Monte
Carlo:

.. math:: G_F(q) = I(A; w_F) = H(A) - \\sum_{f} P(w_F = f)\\, H(A | w_F = f),

in bits, with ``H`` the binary entropy, ``P(yes) = epsilon + (1 - 2 epsilon) P(q(w))`` and
``P(yes | w_F = f)`` the same with ``P(q(w) | w_F = f)``. For ``F`` all features, ``w_F = w``
and ``G(q) = h(P(yes)) - h(epsilon)``: the best question is the one whose truth the posterior
is least sure of. Beside it each question reports the expected drop of each feature's
normalised marginal entropy (3.14), ``H(w_i) - sum_a P(a) H(w_i | a)`` (the unit of
:func:`rabrl_jax.suggest_demonstrations`' gains).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rabrl_jax.engine.logsum import logsumexp
from rabrl_jax.engine.posterior import Posterior
from rabrl_jax.engine.questions import (
    Question,
    check_noise,
    feature_names,
    parse_question,
)
from rabrl_jax.engine.selection import marginals_from_log_prob, normalized_entropy

__all__ = ["candidate_questions", "question_gains", "suggest_questions"]


def candidate_questions(values, names) -> list[Question]:
    """Every pairwise comparison ``w_i >= w_j`` (``i != j``, both orders: a tie answers yes to
    both) and every threshold question ``w_i >= t`` for ``t`` the values of ``W`` but the
    smallest (each splits ``W`` in two)."""
    names = tuple(names)
    D = len(names)
    out = [Question(i, ">=", other=j, names=names) for i in range(D) for j in range(D) if i != j]
    ts = np.unique(np.asarray(values, np.float64))[1:]
    out += [Question(i, ">=", threshold=float(t), names=names) for i in range(D) for t in ts]
    return out


def _h2(p) -> np.ndarray:
    """Binary entropy in bits, 0 at 0 and 1."""
    p = np.clip(np.asarray(p, np.float64), 0.0, 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -(p * np.log2(p) + (1 - p) * np.log2(1 - p))
    return np.where((p <= 0) | (p >= 1), 0.0, h)


def question_gains(log_prob, space, truth, noise: float, features=None):
    """Exact expected information gains of questions (the module's equations).

    Args:
      log_prob: ``[N]`` normalised log posterior over ``space``.
      space: the :class:`rabrl_jax.RewardSpace`.
      truth: ``[Q, N]`` bool, whether question ``q`` holds at weight vector ``n``.
      noise: the answer error rate ``epsilon`` in ``(0, 0.5)``.
      features: ``[F]`` feature indices of interest, or ``None`` for all.

    Returns:
      ``(gain [Q] bits, p_yes [Q], p_true [Q], entropy_drop [Q, D])``.
    """
    e = check_noise(noise)
    lp = np.asarray(log_prob, np.float64)
    p = np.exp(lp - logsumexp(lp))
    truth = np.asarray(truth, bool)
    p_true = truth.astype(np.float64) @ p
    p_yes = e + (1 - 2 * e) * p_true
    D, K = space.num_features, space.num_values
    F = np.arange(D) if features is None else np.asarray(features, np.int64)
    if F.size == D:
        gain = _h2(p_yes) - _h2(e)
    else:
        digits = space.digits(np.arange(space.size))[:, F]
        g = np.ravel_multi_index(tuple(digits.T), (K,) * F.size)
        p_f = np.bincount(g, p, minlength=K**F.size)  # [G]
        t_f = np.stack([np.bincount(g, p * t, minlength=K**F.size) for t in truth])  # [Q, G]
        cond = np.divide(t_f, p_f, out=np.zeros_like(t_f), where=p_f > 0)
        gain = _h2(p_yes) - _h2(e + (1 - 2 * e) * cond) @ p_f
    h_now = normalized_entropy(marginals_from_log_prob(lp - logsumexp(lp), K, D))
    drop = h_now - sum(
        pa[:, None] * normalized_entropy(marginals_from_log_prob(post, K, D))
        for pa, post in _answer_posteriors(lp, truth, e)
    )
    return np.maximum(gain, 0.0), p_yes, p_true, drop


def _answer_posteriors(lp, truth, e):
    """For yes and no: ``(P(a) [Q], log P(w | a) [Q, N])``."""
    for yes in (True, False):
        la = np.where(truth == yes, math.log1p(-e), math.log(e))  # [Q, N]
        joint = lp[None] + la
        z = logsumexp(joint, axis=1, keepdims=True)
        yield np.exp(z[:, 0]), joint - z


def _check_features(features, names) -> np.ndarray | None:
    if features is None:
        return None
    items = [features] if isinstance(features, str | int | np.integer) else list(features)
    out = []
    for f in items:
        if isinstance(f, str):
            if f not in names:
                raise ValueError(f"unknown feature {f!r}; the features are {list(names)}")
            out.append(names.index(f))
        elif isinstance(f, int | np.integer) and 0 <= int(f) < len(names):
            out.append(int(f))
        else:
            raise ValueError(f"features must be names or indices in 0..{len(names) - 1}, got {f!r}")
    if not out:
        raise ValueError("features is empty")
    return np.unique(out)


def suggest_questions(
    posterior: Posterior,
    *,
    features=None,
    noise: float = 0.05,
    names=None,
    questions=None,
) -> list[Question]:
    """Rank yes/no questions to the operator by exact expected information gain (§11.2).

    Args:
      posterior: a :class:`rabrl_jax.Posterior` with one beta.
      features: the features the gain is about (names or indices); ``None``: all, the gain
        about the whole weight vector ``I(A; w)``.
      noise: the operator's error rate ``epsilon`` in ``(0, 0.5)``.
      names: the ``D`` feature names (e.g. a scenario's terrains); ``None``: ``w0, w1, ...``.
      questions: the candidates (:class:`Question` objects or short forms such as
        ``"mud<grass"``); ``None``: :func:`candidate_questions`.

    Returns:
      The questions with ``gain`` (bits), ``p_yes``, ``p_true`` and ``entropy_drop`` filled
      in, highest gain first (ties: candidate order).

    Raises:
      ValueError: on a posterior with several betas, bad names, features, noise or
        questions.
      TypeError: on a posterior that is not a :class:`rabrl_jax.Posterior`.
    """
    if not isinstance(posterior, Posterior):
        raise TypeError(
            f"posterior must be a rabrl_jax.Posterior (exact), got {type(posterior).__name__}"
        )
    if np.ndim(posterior.beta) != 0:
        raise ValueError(
            f"the posterior has several betas ({np.size(posterior.beta)}): rank questions for "
            f"a posterior of one beta"
        )
    space = posterior.space
    names = feature_names(space.num_features, names)
    e = check_noise(noise)
    feats = _check_features(features, names)
    cands = candidate_questions(space.values, names) if questions is None else questions
    qs = [q.with_names(names) if isinstance(q, Question) else parse_question(q, names)
          for q in cands]  # fmt: skip
    for q in qs:
        if q.other is None and q.threshold is None:
            raise ValueError(f"question {q!r} compares with nothing")
    if not qs:
        raise ValueError("no questions given")
    truth = np.stack([q.holds(space.weights) for q in qs])
    gain, p_yes, p_true, drop = question_gains(posterior.log_prob, space, truth, e, feats)
    ranked = [
        dataclasses.replace(q, gain=float(g), p_yes=float(py), p_true=float(pt),
                            entropy_drop=tuple(float(x) for x in d))
        for q, g, py, pt, d in zip(qs, gain, p_yes, p_true, drop, strict=True)
    ]  # fmt: skip
    order = sorted(range(len(ranked)), key=lambda i: -ranked[i].gain)
    return [ranked[i] for i in order]
