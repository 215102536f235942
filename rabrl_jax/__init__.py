"""rabrl_jax: batched Bayesian inverse reinforcement learning for terrain-aware navigation.

Risk-averse Bayesian reward learning (RABRL): a linear reward over terrain features learned
from demonstrations under a maximum-entropy demonstrator model, the exact posterior over a
discrete reward space, and risk-averse weights for costmaps. The method is in
``docs/method.md``: citations ``§N`` in docstrings and messages are its sections, ``(3.x)``
and ``(4.x)`` the source's equations it restates.

Layers, each importing only those below it: :mod:`rabrl_jax.engine` (MDP, solver, priors,
posterior, selection, MCMC, sweeps), :mod:`rabrl_jax.nav` (costmaps, planning, metrics),
:mod:`rabrl_jax.scenarios`, :mod:`rabrl_jax.experiments`, and the CLI :mod:`rabrl_jax.cli`.

The public API is re-exported here, one name per line.

Calling convention
------------------
The entry points (:func:`discrete_posterior`, :func:`sweep`, :func:`mcmc_posterior`,
:func:`suggest_demonstrations`, and the planners of :mod:`rabrl_jax.nav`) take:

- the data positionally: ``(mdp, demos, space)`` for the exact posterior and the sweep,
  ``(mdp, demos)`` for MCMC, ``(mdp, posterior, ...)`` for what uses a fitted posterior;
- everything else keyword-only, one name and one meaning each: ``beta`` the demonstrator's
  confidence (a scalar; the exact posterior also takes a 1-D array and batches it), ``betas``
  and ``epsilons`` only for a sweep's grid, ``epsilon`` the entropy rule's acceptable risk
  (default :data:`rabrl_jax.engine.selection.DEFAULT_EPSILON` = 0.01 where it has one),
  ``step_cost`` (``None``: :func:`default_step_cost`), ``options`` the
  :class:`SolverOptions`, ``key`` a ``jax.random`` key;
- ``prior=None`` everywhere, meaning the default prior of the space, under which a feature
  without evidence keeps a uniform marginal and is flagged (§5): the modified uniform prior
  for the discrete space, the box spanned by the bins for MCMC;
- execution settings (how it runs, never what it computes) as keywords, the fields of
  :class:`ExecutionSettings` (``devices=2, memory_budget=..., max_seconds=..., progress=True``),
  or gathered once as ``settings=ExecutionSettings(...)``; an entry point refuses a setting
  it has no use for.
"""

from rabrl_jax.engine import priors
from rabrl_jax.scenarios import village
from rabrl_jax.engine.baseline import maxent_irl
from rabrl_jax.nav.costmap import Costmap
from rabrl_jax.nav.costmap import costmap
from rabrl_jax.nav.costmap import costmaps
from rabrl_jax.nav.costmap import unobserved
from rabrl_jax.nav.costmap_files import load_costmap
from rabrl_jax.nav.costmap_files import save_costmap
from rabrl_jax.engine.compile_cache import enable_compilation_cache
from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.devices import use_host_devices
from rabrl_jax.engine.mdp import GridMDP
from rabrl_jax.engine.mdp import SolverOptions
from rabrl_jax.engine.mdp import expected_feature_counts
from rabrl_jax.engine.mdp import log_likelihood
from rabrl_jax.engine.mdp import soft_values
from rabrl_jax.engine.mdp import state_visitation
from rabrl_jax.nav.metrics import WelchResult
from rabrl_jax.nav.metrics import modified_hausdorff
from rabrl_jax.nav.metrics import path_length
from rabrl_jax.nav.metrics import risk
from rabrl_jax.nav.metrics import welch_test
from rabrl_jax.nav.planning import path_cost
from rabrl_jax.nav.planning import plan
from rabrl_jax.nav.cvar_planner import CVaRPlan
from rabrl_jax.nav.cvar_planner import cvar_plan
from rabrl_jax.nav.monitor import PlanReport
from rabrl_jax.nav.monitor import monitor_plan
from rabrl_jax.nav.risk_layers import cvar_costmap
from rabrl_jax.nav.risk_layers import save_risk_layers
from rabrl_jax.nav.risk_layers import uncertainty_costmap
from rabrl_jax.engine.query_ranking import Query
from rabrl_jax.engine.mdp.simulate import simulate_demonstration
from rabrl_jax.engine.query_ranking import suggest_demonstrations
from rabrl_jax.engine.questions import Question
from rabrl_jax.engine.questions import parse_question
from rabrl_jax.engine.question_ranking import suggest_questions
from rabrl_jax.engine.support import Support
from rabrl_jax.nav.evaluation import PathEvaluator
from rabrl_jax.engine.posterior import Posterior
from rabrl_jax.engine.priors import BoxPrior
from rabrl_jax.engine.priors import DirichletSoftmaxPrior
from rabrl_jax.engine.priors import GaussianPrior
from rabrl_jax.engine.reward_space import RewardSpace
from rabrl_jax.engine.reward_space import default_step_cost
from rabrl_jax.engine.posterior import discrete_posterior
from rabrl_jax.scenarios import Scenario
from rabrl_jax.scenarios import TestCase
from rabrl_jax.scenarios import load_scenario
from rabrl_jax.scenarios import save_scenario
from rabrl_jax.engine.selection import normalized_entropy
from rabrl_jax.engine.selection import risk_averse_weights
from rabrl_jax.engine.selection import select_weights
from rabrl_jax.engine.budget import ExecutionSettings
from rabrl_jax.engine.sweep import ChunkStore
from rabrl_jax.engine.sweep import StoreMismatch
from rabrl_jax.engine.sweep import SweepEstimate
from rabrl_jax.engine.sweep import SweepResult
from rabrl_jax.engine.sweep import SweepStats
from rabrl_jax.engine.sweep import estimate_sweep
from rabrl_jax.engine.sweep import sweep

# blackjax starts the JAX backend when it is imported, which would make use_host_devices()
# ineffective: the MCMC API is loaded on first use (PEP 562).
_LAZY = {
    "mcmc": None,
    "MCMCDiagnostics": "rabrl_jax.engine.mcmc",
    "MCMCResult": "rabrl_jax.engine.mcmc",
    "mcmc_posterior": "rabrl_jax.engine.mcmc",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module = importlib.import_module("rabrl_jax.engine.mcmc")
        return module if _LAZY[name] is None else getattr(module, name)
    raise AttributeError(f"module 'rabrl_jax' has no attribute {name!r}")


__version__ = "0.1.0"

__all__ = [
    "BoxPrior",
    "CVaRPlan",
    "ChunkStore",
    "Costmap",
    "Demonstration",
    "DirichletSoftmaxPrior",
    "ExecutionSettings",
    "GaussianPrior",
    "GridMDP",
    "MCMCDiagnostics",
    "MCMCResult",
    "PathEvaluator",
    "PlanReport",
    "Posterior",
    "Query",
    "Question",
    "RewardSpace",
    "Scenario",
    "SolverOptions",
    "Support",
    "StoreMismatch",
    "SweepEstimate",
    "SweepResult",
    "SweepStats",
    "TestCase",
    "WelchResult",
    "costmap",
    "costmaps",
    "cvar_costmap",
    "cvar_plan",
    "default_step_cost",
    "discrete_posterior",
    "enable_compilation_cache",
    "estimate_sweep",
    "expected_feature_counts",
    "load_costmap",
    "load_scenario",
    "log_likelihood",
    "maxent_irl",
    "mcmc",
    "mcmc_posterior",
    "modified_hausdorff",
    "monitor_plan",
    "normalized_entropy",
    "parse_question",
    "path_cost",
    "path_length",
    "plan",
    "priors",
    "risk",
    "risk_averse_weights",
    "save_costmap",
    "save_risk_layers",
    "save_scenario",
    "select_weights",
    "simulate_demonstration",
    "soft_values",
    "state_visitation",
    "suggest_demonstrations",
    "suggest_questions",
    "uncertainty_costmap",
    "unobserved",
    "sweep",
    "use_host_devices",
    "village",
    "welch_test",
]
