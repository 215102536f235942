"""The exact posterior over a discrete reward space (§3-4).

``log P(w | D) = log P(D | w) + log P(w) - log P(D)`` at every one of the ``|W|^D`` weight
vectors (3.3), normalised with ``logsumexp``: :func:`discrete_posterior` runs the pipeline of
:mod:`rabrl_jax.engine.exact` (checks and plan, the batched solve, assembly) and returns a
:class:`Posterior`.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from rabrl_jax.engine import exact, questions, selection, update
from rabrl_jax.engine import priors as priors_
from rabrl_jax.engine.budget import ExecutionSettings
from rabrl_jax.engine.exact import Diagnostics
from rabrl_jax.engine.logsum import logsumexp
from rabrl_jax.engine.mdp import GridMDP, SolverOptions
from rabrl_jax.engine.precision import warn_if_imprecise
from rabrl_jax.engine.reward_space import RewardSpace
from rabrl_jax.engine.support import DEFAULT_MASS_TOL, Support
from rabrl_jax.engine.validation import check_beta, check_step_cost

__all__ = ["Diagnostics", "Posterior", "discrete_posterior"]


@dataclasses.dataclass(frozen=True, eq=False)
class Posterior:
    """The exact posterior over a discrete reward space (§4).

    With a scalar ``beta`` the arrays have no leading axis; with ``B`` betas they have a
    leading ``[B]`` axis.

    Attributes:
      space: the :class:`RewardSpace`.
      beta: scalar, or ``[B]``.
      step_cost: the step cost ``c`` that was used.
      log_prob: ``[N]`` or ``[B, N]`` normalised log posterior.
      log_likelihood: ``[N]`` or ``[B, N]`` log P(demos | w), summed over demonstrations.
      log_prior: ``[N]``.
      demo_log_likelihood: ``[N, M]`` or ``[B, N, M]`` per demonstration.
      diagnostics: :class:`Diagnostics`.
      solves: what :meth:`update` reuses of the solves (the map's fingerprint, per goal the
        convergence flags and, when kept, the soft values); ``None`` for a posterior that
        does not record them (:meth:`from_prior`, :func:`rabrl_jax.sweep`).
    """

    space: RewardSpace
    beta: float | np.ndarray
    step_cost: float
    log_prob: np.ndarray
    log_likelihood: np.ndarray
    log_prior: np.ndarray
    demo_log_likelihood: np.ndarray
    diagnostics: Diagnostics
    solves: update.SolveState | None = None

    @property
    def weights(self) -> np.ndarray:
        """``[N, D]`` weight vectors."""
        return self.space.weights

    @property
    def values(self) -> np.ndarray:
        """``[K]`` the value set ``W``."""
        return self.space.values

    @property
    def prob(self) -> np.ndarray:
        return np.exp(self.log_prob)

    def marginals(self) -> np.ndarray:
        """``[D, K]`` (or ``[B, D, K]``) marginal of each feature over ``W`` (3.13)."""
        return selection.marginals_from_log_prob(
            self.log_prob, self.space.num_values, self.space.num_features
        )

    def entropy(self) -> np.ndarray:
        """``[D]`` (or ``[B, D]``) normalised marginal entropy (3.14), in ``[0, 1]``."""
        return selection.normalized_entropy(self.marginals())

    def mean(self) -> np.ndarray:
        """``[D]`` (or ``[B, D]``) posterior mean weights."""
        return self.marginals() @ self.space.values

    def map_weights(self) -> np.ndarray:
        """``[D]`` (or ``[B, D]``) maximum a posteriori weight vector."""
        return self.space.weights[np.argmax(self.log_prob, axis=-1)]

    def risk_averse_weights(self, epsilon) -> np.ndarray:
        """See :func:`rabrl_jax.risk_averse_weights`."""
        return selection.risk_averse_weights(self, epsilon)

    def support(self, *, mass_tol: float = DEFAULT_MASS_TOL) -> Support:
        """The weight vectors that carry the posterior's mass (:meth:`Support.from_log_prob`):
        the least probable ones whose total mass is at most ``mass_tol`` are left out.

        Raises:
          ValueError: on a posterior with several betas or a bad ``mass_tol``.
        """
        return Support.from_log_prob(self.log_prob, self.space.weights, mass_tol=mass_tol)

    @classmethod
    def from_prior(cls, space: RewardSpace, *, beta: float, step_cost: float, prior=None):
        """The posterior before any demonstration: the prior itself (``log_likelihood`` 0,
        no demonstrations), for a demonstrator of confidence ``beta`` and step cost ``c``
        (e.g. to rank the first queries, :func:`rabrl_jax.suggest_demonstrations`).

        Args:
          prior: a discrete prior or a log-prior array ``[N]``; ``None`` is
            :func:`rabrl_jax.priors.modified_uniform`.
        """
        if not isinstance(space, RewardSpace):
            raise TypeError(f"space must be a RewardSpace, got {type(space).__name__}")
        b = check_beta(beta)
        c = check_step_cost(step_cost)
        log_prior = (
            priors_.modified_uniform() if prior is None else priors_.resolve(prior)
        ).log_prob(space)
        N = space.size
        diag = Diagnostics(
            np.zeros((0, 2), np.int64), np.zeros(0, np.int64), 0, np.zeros(0, np.int64), 0.0
        )
        return cls(space, b, c, log_prior, np.zeros(N), log_prior, np.zeros((N, 0)), diag)

    def answer(self, question, yes: bool, *, noise: float = 0.05, names=None) -> Posterior:
        """The posterior after the operator's answer to a yes/no question
        (:mod:`rabrl_jax.engine.questions`), answers wrong with probability ``noise``:

        .. math:: \\log P(w | D, A) = \\log P(w | D) + \\log P(A | w) - \\log P(A | D),
            \\quad P(A | w) = 1 - \\epsilon \\text{ if the answer matches } q(w)
            \\text{ else } \\epsilon.

        The answer's likelihood is folded into ``log_prior`` (normalised), so that
        :meth:`update` and a refit with ``prior=post.log_prior`` keep it; ``log_likelihood``,
        ``demo_log_likelihood``, diagnostics and kept solves stay those of the
        demonstrations. With several betas every beta's posterior is conditioned.

        Args:
          question: a :class:`rabrl_jax.Question`, or its short form (``"mud<grass"``) read
            with ``names``.
          yes: the answer, ``True`` or ``False``.
          noise: the error rate ``epsilon`` in ``(0, 0.5)``.
          names: the feature names for a short form (default ``w0, w1, ...``).

        Raises:
          ValueError: on a bad question (unknown name, syntax, index out of range), a non-bool
            answer or a noise outside ``(0, 0.5)``.
        """
        D = self.space.num_features
        e = questions.check_noise(noise)
        if not isinstance(yes, bool | np.bool_):
            raise ValueError(f"yes must be True or False, got {yes!r}")
        if isinstance(question, str):
            question = questions.parse_question(question, questions.feature_names(D, names))
        if not isinstance(question, questions.Question):
            raise ValueError(f"question must be a Question or its short form, got {question!r}")
        if max(question.feature, question.other or 0) >= D or (
            question.names and len(question.names) != D
        ):
            raise ValueError(f"question {question.short!r} is not about these {D} features")
        la = questions.answer_log_likelihood(question, bool(yes), self.space.weights, e)
        lp = self.log_prior + la
        lp = lp - logsumexp(lp)
        post = self.log_prob + la
        post = post - logsumexp(post, axis=-1, keepdims=True)
        return dataclasses.replace(self, log_prior=lp, log_prob=post)

    @classmethod
    def from_assembled(
        cls, p: exact.Problem, a: exact.Assembled, solves: update.SolveState | None = None
    ) -> Posterior:
        """The posterior of problem ``p`` from its assembly (no leading axis for a scalar
        ``beta``)."""
        if p.scalar:
            return cls(
                p.space, float(p.betas[0]), p.step_cost, a.log_prob[0], a.log_likelihood[0],
                p.log_prior, a.demo_log_likelihood[0], a.diagnostics, solves,
            )  # fmt: skip
        return cls(
            p.space, p.betas, p.step_cost, a.log_prob, a.log_likelihood, p.log_prior,
            a.demo_log_likelihood, a.diagnostics, solves,
        )  # fmt: skip

    def update(
        self,
        mdp: GridMDP,
        demos,
        *,
        options: SolverOptions | None = None,
        keep_values: bool | None = None,
        settings: ExecutionSettings | None = None,
        **overrides,
    ) -> Posterior:
        """The posterior with more demonstrations, without solving again what was solved
        (:mod:`rabrl_jax.engine.update`).

        .. math:: \\log P(w | D, D') = \\log P(w | D) + \\sum_{\\xi \\in D'} \\log P(\\xi | w)
            - \\log P(D' | D)

        Demonstrations towards a goal whose soft values this posterior keeps cost no solve
        (their terms ``sum_t log pi_w(a_t | s_t)`` are gathered from the kept values); every
        other goal costs one batched solve over the weight vectors (as a fit would). The
        result is :func:`discrete_posterior` on all demonstrations (old first, then
        ``demos``), with the same prior, beta(s), step cost and solver options, and its
        diagnostics (goals, non-convergence, sweeps, impossible demonstrations) over all of
        them; ``diagnostics.seconds`` is this update's solve time. The float32 precision check
        is run for the new demonstrations at the new MAP weights.

        Args:
          mdp: the map of the fit (checked by a fingerprint of its features, obstacles, moves,
            dtype and solver); any map of the right feature count for :meth:`from_prior`.
          demos: a :class:`Demonstration` or a sequence of them.
          options: :class:`SolverOptions`; ``None`` uses the fit's (another value is refused).
          keep_values: keep the soft values of newly solved goals for later updates
            (``[B N', Hb, Wb]`` per goal in the map's dtype). ``None``: as this posterior does,
            and for :meth:`from_prior` when one goal's values take at most
            :data:`rabrl_jax.engine.update.KEEP_VALUES_BYTES`.
          settings, **overrides: :class:`rabrl_jax.ExecutionSettings` (as
            :func:`discrete_posterior`).

        Returns:
          :class:`Posterior`.

        Raises:
          ValueError: on a map other than the fit's, a space of another feature count, other
            solver options, a posterior that does not record its solves (from
            :func:`rabrl_jax.sweep`), bad demonstrations, or what :func:`discrete_posterior`
            refuses before its solve, all before any solve; after it, as
            :func:`discrete_posterior`, a demonstration impossible under every weight vector
            or likelihoods that do not normalise.
        """
        p, ll, conv, iters, seconds, state, (new, ll_new, rnd) = update.prepare_update(
            self, mdp, demos, options=options, settings=settings, keep_values=keep_values,
            **overrides,
        )  # fmt: skip
        post = Posterior.from_assembled(p, exact.assemble(p, ll, conv, iters, seconds), state)
        _check_map_precision(p, new, state.options, post, exact.Batch(ll_new, None, None, rnd))
        return post


def discrete_posterior(
    mdp: GridMDP,
    demos,
    space: RewardSpace,
    *,
    beta,
    prior=None,
    step_cost: float | None = None,
    options: SolverOptions | None = None,
    settings: ExecutionSettings | None = None,
    keep_values: bool = False,
    **overrides,
) -> Posterior:
    """The exact posterior at every weight vector of ``space`` (§4, (3.3)).

    .. math:: \\log P(w | D) = \\sum_i \\log P(\\xi_i | w) + \\log P(w) - \\log P(D)

    Features that are zero on every passable cell do not change the likelihood: only the
    distinct likelihoods are solved (:mod:`rabrl_jax.engine.exact`), the prior is applied on
    the full space.

    Args:
      mdp: the grid.
      demos: a :class:`Demonstration` or a sequence of them.
      space: the :class:`RewardSpace`; its ``num_features`` must equal the map's ``D``.
      beta: demonstrator confidence ``>= 0``, or a 1-D array of them (then every array of the
        result has a leading ``[B]`` axis; all betas run in the same batched pass).
      prior: a prior from :mod:`rabrl_jax.engine.priors`, or a log-prior array ``[|W|^D]``;
        ``None`` (default) is :func:`rabrl_jax.priors.modified_uniform`.
      step_cost: ``c``; ``None`` uses :func:`default_step_cost` (recorded on the result).
      options: :class:`SolverOptions`.
      settings: :class:`rabrl_jax.ExecutionSettings`: devices, memory budget, chunk size,
        ``max_seconds`` (default 1 hour), progress (none of them changes the result).
      keep_values: keep every goal's soft values under every weight vector
        (``[B N', Hb, Wb]`` per goal, map dtype, on the host), so that
        :meth:`Posterior.update` adds demonstrations towards these goals without a solve.
      **overrides: fields of :class:`rabrl_jax.ExecutionSettings` to replace, e.g.
        ``devices=2, memory_budget=2**30, max_seconds=None, progress=True``.

    Returns:
      :class:`Posterior`.

    Raises:
      ValueError: on bad input, a space too large for host memory or ``max_seconds``, a
        step cost below the convergence bound, rewards too large to resolve, a likelihood that
        cannot be normalised, or a demonstration that is impossible under every weight vector
        (with its index) (:mod:`rabrl_jax.engine.guards`).
      TypeError: on an unknown setting.
    """
    cfg = ExecutionSettings.make(settings, what="discrete_posterior", **overrides)
    if not isinstance(keep_values, bool | np.bool_):
        raise ValueError(f"keep_values must be True or False, got {keep_values!r}")
    p = exact.prepare(
        mdp, demos, space, beta=beta, prior=prior, step_cost=step_cost, options=options,
        settings=cfg, what="reward space",
    )  # fmt: skip
    rows = p.estimate.num_rows
    values = update.values_array(p, rows) if keep_values else None
    bar, own_bar = _progress_bar(cfg.progress, rows)
    t0 = time.perf_counter()
    try:
        batch = exact.solve_batch(
            p.mdp, p.arrays, p.thetas(0, rows), p.step_cost, p.st, chunk=p.estimate.chunk,
            devices=p.devices, progress=bar, values_out=values,
        )  # fmt: skip
    finally:
        if own_bar:
            bar.close()
    seconds = time.perf_counter() - t0
    ll, conv, iters = exact.expand(p, batch.ll, batch.conv, batch.iters)
    state = update.solve_state(p, batch, options, values)
    post = Posterior.from_assembled(p, exact.assemble(p, ll, conv, iters, seconds), state)
    _check_map_precision(p, demos, options, post, batch)
    return post


def _progress_bar(progress, total: int):
    """``(bar, owned)``: a tqdm bar for ``progress=True``, the caller's object otherwise."""
    if progress is True:
        from tqdm.auto import tqdm

        return tqdm(total=total, unit="w", desc="posterior"), True
    return (progress or None), False


def _check_map_precision(p: exact.Problem, demos, options, post: Posterior, batch) -> None:
    """float32 precision on long paths (§2), at the MAP weights of each beta: the solve's
    bound, measured against float64 when the bound does not rule an error out."""
    n = p.reduced.space.size
    log_prob = np.reshape(post.log_prob, (p.betas.size, -1))
    for b, lp in enumerate(log_prob):
        full = int(np.argmax(lp))
        row = b * n + int(p.reduced.rows_of(full))
        warn_if_imprecise(
            p.mdp, demos, p.thetas(row, row + 1)[0], p.step_cost, options, batch.ll[row],
            batch.rounding[row], "discrete_posterior (at the MAP weights)", stacklevel=4,
        )  # fmt: skip
