"""rabrl_jax: batched Bayesian inverse reinforcement learning for terrain-aware navigation.

Risk-averse Bayesian reward learning (RABRL): a linear reward over terrain features learned
from demonstrations under a maximum-entropy demonstrator model, the exact posterior over a
discrete reward space, and risk-averse weights for costmaps. See ``SPEC.md``.

The public API is re-exported here, one name per line.
"""

from rabrl_jax import priors
from rabrl_jax import village
from rabrl_jax.baseline import maxent_irl
from rabrl_jax.costmap import Costmap
from rabrl_jax.costmap import costmap
from rabrl_jax.costmap import load_costmap
from rabrl_jax.costmap import save_costmap
from rabrl_jax.demonstrations import Demonstration
from rabrl_jax.devices import use_host_devices
from rabrl_jax.mdp import GridMDP
from rabrl_jax.mdp import SolverOptions
from rabrl_jax.mdp import expected_feature_counts
from rabrl_jax.mdp import log_likelihood
from rabrl_jax.mdp import soft_values
from rabrl_jax.mdp import state_visitation
from rabrl_jax.metrics import WelchResult
from rabrl_jax.metrics import modified_hausdorff
from rabrl_jax.metrics import path_length
from rabrl_jax.metrics import risk
from rabrl_jax.metrics import welch_test
from rabrl_jax.planning import path_cost
from rabrl_jax.planning import plan
from rabrl_jax.posterior import Posterior
from rabrl_jax.posterior import RewardSpace
from rabrl_jax.posterior import default_step_cost
from rabrl_jax.posterior import discrete_posterior
from rabrl_jax.scenario import Scenario
from rabrl_jax.scenario import TestCase
from rabrl_jax.scenario import load_scenario
from rabrl_jax.scenario import save_scenario
from rabrl_jax.selection import normalized_entropy
from rabrl_jax.selection import risk_averse_weights
from rabrl_jax.selection import select_weights
from rabrl_jax.store import ChunkStore
from rabrl_jax.store import StoreMismatch
from rabrl_jax.sweep import SweepEstimate
from rabrl_jax.sweep import SweepResult
from rabrl_jax.sweep import SweepStats
from rabrl_jax.sweep import estimate_sweep
from rabrl_jax.sweep import sweep

# blackjax starts the JAX backend when it is imported, which would make use_host_devices()
# ineffective: the MCMC API is loaded on first use (PEP 562).
_LAZY = {
    "mcmc": None,
    "BoxPrior": "rabrl_jax.mcmc",
    "DirichletSoftmaxPrior": "rabrl_jax.mcmc",
    "GaussianPrior": "rabrl_jax.mcmc",
    "MCMCDiagnostics": "rabrl_jax.mcmc",
    "MCMCResult": "rabrl_jax.mcmc",
    "mcmc_posterior": "rabrl_jax.mcmc",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module = importlib.import_module("rabrl_jax.mcmc")
        return module if _LAZY[name] is None else getattr(module, name)
    raise AttributeError(f"module 'rabrl_jax' has no attribute {name!r}")


__version__ = "0.1.0"

__all__ = [
    "BoxPrior",
    "ChunkStore",
    "Costmap",
    "Demonstration",
    "DirichletSoftmaxPrior",
    "GaussianPrior",
    "GridMDP",
    "MCMCDiagnostics",
    "MCMCResult",
    "Posterior",
    "RewardSpace",
    "Scenario",
    "SolverOptions",
    "StoreMismatch",
    "SweepEstimate",
    "SweepResult",
    "SweepStats",
    "TestCase",
    "WelchResult",
    "costmap",
    "default_step_cost",
    "discrete_posterior",
    "estimate_sweep",
    "expected_feature_counts",
    "load_costmap",
    "load_scenario",
    "log_likelihood",
    "maxent_irl",
    "mcmc",
    "mcmc_posterior",
    "modified_hausdorff",
    "normalized_entropy",
    "path_cost",
    "path_length",
    "plan",
    "priors",
    "risk",
    "risk_averse_weights",
    "save_costmap",
    "save_scenario",
    "select_weights",
    "soft_values",
    "state_visitation",
    "sweep",
    "use_host_devices",
    "village",
    "welch_test",
]
