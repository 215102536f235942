"""rabrl_jax: batched Bayesian inverse reinforcement learning for terrain-aware navigation.

Risk-averse Bayesian reward learning (RABRL): a linear reward over terrain features learned
from demonstrations under a maximum-entropy demonstrator model, the exact posterior over a
discrete reward space, and risk-averse weights for costmaps. See ``SPEC.md``.
"""

from rabrl_jax import priors
from rabrl_jax.demonstrations import Demonstration
from rabrl_jax.devices import use_host_devices
from rabrl_jax.mdp import (
    GridMDP,
    SolverOptions,
    expected_feature_counts,
    log_likelihood,
    soft_values,
    state_visitation,
)
from rabrl_jax.posterior import Posterior, RewardSpace, default_step_cost, discrete_posterior
from rabrl_jax.selection import normalized_entropy, risk_averse_weights, select_weights

__version__ = "0.1.0"

__all__ = [
    "Demonstration",
    "GridMDP",
    "Posterior",
    "RewardSpace",
    "SolverOptions",
    "default_step_cost",
    "discrete_posterior",
    "expected_feature_counts",
    "log_likelihood",
    "normalized_entropy",
    "priors",
    "risk_averse_weights",
    "select_weights",
    "soft_values",
    "state_visitation",
    "use_host_devices",
]
