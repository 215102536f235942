"""Continuous posteriors over reward weights by MCMC (§4-5).

The discrete posterior (:func:`rabrl_jax.discrete_posterior`) grows as ``|W|^D``. For more
features or finer values this package samples the continuous posterior over ``w in R^D``

.. math:: \\log p(w | D) = \\sum_i \\log P(\\xi_i | w) + \\log p(w) + \\text{const}

(§2 likelihood, §4 continuous priors) with `blackjax <https://blackjax-devs.github.io>`_
samplers, several chains in one ``vmap``, and selects risk-averse weights from histograms of
the samples on user bins (§5)::

    res = rabrl_jax.mcmc_posterior(mdp, demos, beta=1.0, prior=GaussianPrior(0.0, 1.0),
                                   step_cost=5.0, key=jax.random.key(0))
    print(res.summary())
    w = res.risk_averse_weights(0.1)

Samplers (``sampler=``), one module each with ``warmup``/``step`` kernels for one chain:

- ``"nuts"`` (default, :mod:`.nuts`): ``blackjax.nuts`` with ``blackjax.window_adaptation``
  (step size and diagonal mass matrix, target acceptance 0.8), one adaptation per chain.
- ``"mala"`` (:mod:`.mala`): ``blackjax.mala`` with a diagonal preconditioner: warm-up tunes
  the step size with blackjax's dual averaging (target 0.574) and per-coordinate scales with
  blackjax's Welford estimator over Stan-like doubling windows.
- ``"rwm"`` (:mod:`.rwm`): random-walk Metropolis moving one coordinate at a time (the
  PolicyWalk proposal), built on ``blackjax.additive_step_random_walk``; one sample is a
  systematic sweep over the ``D`` coordinates, each with its own scale tuned by dual averaging.

Warm starts (``warm_start=True``, §11.4): MALA and RWM sample with kernels of their own
(``mala.warm_step``, ``rwm.warm_step``: blackjax's transitions, same keys and arithmetic) whose
state carries each chain's soft values; each proposal is solved from them and returns its own
values, kept when it is accepted. Warm-up (blackjax's adaptation) is unchanged and cold.

The rest: :mod:`.density` (the log-densities), :mod:`.chains` (compiling and running chains),
:mod:`.diagnostics` (R-hat, ESS, histograms and their entropy), :mod:`.result`
(:class:`MCMCResult`, :class:`MCMCDiagnostics`), :mod:`.driver` (:func:`mcmc_posterior`,
:func:`sample_log_density`); the priors live in :mod:`rabrl_jax.engine.priors.continuous`.

Support and priors. Priors with bounded support (:class:`BoxPrior`) are sampled in an
unconstrained space (a logistic transform with its log-Jacobian); samples are reported in weight
space. With the undiscounted model the soft values only converge when every step has negative
soft value (§2). The sampler's support is therefore restricted to the weight vectors with
``beta * max_s w . phi(s) + log|A| <= c - margin`` (``margin`` = :data:`BOUND_MARGIN`); outside
it the log-density is ``-inf`` and the solver never runs there. Choose ``step_cost`` so that
this region holds the posterior mass you care about (``step_cost=None`` uses
:func:`rabrl_jax.default_step_cost` for the bin values, which allows ``w_i`` up to about
``max(W) + 0.45 / beta`` for one-hot features).

Gradients: the adjoint ``custom_vjp`` of the engine (see :mod:`.gradients`); its comparison
with unrolled differentiation is in ``docs/benchmarks.md``.
"""

from rabrl_jax.engine.mcmc.chains import SAMPLERS
from rabrl_jax.engine.mcmc.density import BOUND_MARGIN
from rabrl_jax.engine.mcmc.diagnostics import DEFAULT_BIN_VALUES
from rabrl_jax.engine.mcmc.driver import mcmc_posterior, sample_log_density
from rabrl_jax.engine.mcmc.gradients import GRADIENT_FIGURES
from rabrl_jax.engine.mcmc.result import MCMCDiagnostics, MCMCResult
from rabrl_jax.engine.priors.continuous import (
    BoxPrior,
    ContinuousPrior,
    DirichletSoftmaxPrior,
    GaussianPrior,
    default_prior,
)

__all__ = [
    "BOUND_MARGIN",
    "DEFAULT_BIN_VALUES",
    "GRADIENT_FIGURES",
    "SAMPLERS",
    "BoxPrior",
    "ContinuousPrior",
    "DirichletSoftmaxPrior",
    "GaussianPrior",
    "MCMCDiagnostics",
    "MCMCResult",
    "default_prior",
    "mcmc_posterior",
    "sample_log_density",
]
