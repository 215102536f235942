"""Priors over reward weights (§3-4).

- :mod:`rabrl_jax.engine.priors.discrete`: priors over the discrete reward space ``W^D`` for
  :func:`rabrl_jax.discrete_posterior` (``uniform``, ``modified_uniform``, ``dirichlet``,
  ``from_log_prob``), each with ``log_prob(space) -> [|W|^D]``.
- :mod:`rabrl_jax.engine.priors.continuous`: densities over ``w in R^D`` for the MCMC
  posterior (:class:`GaussianPrior`, :class:`BoxPrior`, :class:`DirichletSoftmaxPrior`), each
  owning its log-density and its map to the sampler's unconstrained space.

::

    prior = rabrl_jax.priors.modified_uniform()
    prior = rabrl_jax.priors.dirichlet([1.5, 4.0, 1.5])  # prefers feature 1
    prior = rabrl_jax.priors.BoxPrior(-2.5, 1.5)        # continuous, for MCMC
"""

from rabrl_jax.engine.priors.continuous import (
    BoxPrior,
    ContinuousPrior,
    DirichletSoftmaxPrior,
    GaussianPrior,
    default_prior,
    resolve_continuous,
)
from rabrl_jax.engine.priors.discrete import (
    Dirichlet,
    LogProb,
    ModifiedUniform,
    Prior,
    Uniform,
    dirichlet,
    from_log_prob,
    modified_uniform,
    resolve,
    uniform,
)

__all__ = [
    "BoxPrior",
    "ContinuousPrior",
    "Dirichlet",
    "DirichletSoftmaxPrior",
    "GaussianPrior",
    "LogProb",
    "ModifiedUniform",
    "Prior",
    "Uniform",
    "default_prior",
    "dirichlet",
    "from_log_prob",
    "modified_uniform",
    "resolve",
    "resolve_continuous",
    "uniform",
]
