"""rabrl_jax: batched Bayesian inverse reinforcement learning for terrain-aware navigation.

Risk-averse Bayesian reward learning (RABRL): a linear reward over terrain features learned
from demonstrations under a maximum-entropy demonstrator model, the exact posterior over a
discrete reward space, and risk-averse weights for costmaps. The method is in
``docs/method.md``: citations ``§N`` in docstrings and messages are its sections, ``(3.x)``
and ``(4.x)`` the source's equations it restates.

Layers, each importing only those below it: :mod:`rabrl_jax.engine` (MDP, solver, priors,
posterior, selection, MCMC, sweeps), :mod:`rabrl_jax.nav` (costmaps, planning, metrics),
:mod:`rabrl_jax.scenarios`, :mod:`rabrl_jax.experiments`, and the CLI :mod:`rabrl_jax.cli`.

The public API is re-exported here, one name per line (:data:`_EXPORTS`: each name and the
module it comes from). Names are loaded on first use (PEP 562), so that ``import rabrl_jax``
costs no JAX import and starts no JAX backend: ``rabrl --help`` answers at once, and
:func:`use_host_devices` still works after the import.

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

import importlib

_EXPORTS = {
    "maxent_irl": "rabrl_jax.engine.baseline",
    "ExecutionSettings": "rabrl_jax.engine.budget",
    "enable_compilation_cache": "rabrl_jax.engine.compile_cache",
    "Demonstration": "rabrl_jax.engine.demonstrations",
    "use_host_devices": "rabrl_jax.engine.devices",
    "MCMCDiagnostics": "rabrl_jax.engine.mcmc",
    "MCMCResult": "rabrl_jax.engine.mcmc",
    "mcmc": "rabrl_jax.engine.mcmc",
    "mcmc_posterior": "rabrl_jax.engine.mcmc",
    "GridMDP": "rabrl_jax.engine.mdp",
    "SolverOptions": "rabrl_jax.engine.mdp",
    "expected_feature_counts": "rabrl_jax.engine.mdp",
    "log_likelihood": "rabrl_jax.engine.mdp",
    "soft_values": "rabrl_jax.engine.mdp",
    "state_visitation": "rabrl_jax.engine.mdp",
    "simulate_demonstration": "rabrl_jax.engine.mdp.simulate",
    "Posterior": "rabrl_jax.engine.posterior",
    "discrete_posterior": "rabrl_jax.engine.posterior",
    "BoxPrior": "rabrl_jax.engine.priors",
    "DirichletSoftmaxPrior": "rabrl_jax.engine.priors",
    "GaussianPrior": "rabrl_jax.engine.priors",
    "priors": "rabrl_jax.engine.priors",
    "Query": "rabrl_jax.engine.query_ranking",
    "suggest_demonstrations": "rabrl_jax.engine.query_ranking",
    "suggest_questions": "rabrl_jax.engine.question_ranking",
    "Question": "rabrl_jax.engine.questions",
    "parse_question": "rabrl_jax.engine.questions",
    "RewardSpace": "rabrl_jax.engine.reward_space",
    "default_step_cost": "rabrl_jax.engine.reward_space",
    "normalized_entropy": "rabrl_jax.engine.selection",
    "risk_averse_weights": "rabrl_jax.engine.selection",
    "select_weights": "rabrl_jax.engine.selection",
    "Support": "rabrl_jax.engine.support",
    "ChunkStore": "rabrl_jax.engine.sweep",
    "StoreMismatch": "rabrl_jax.engine.sweep",
    "SweepEstimate": "rabrl_jax.engine.sweep",
    "SweepResult": "rabrl_jax.engine.sweep",
    "SweepStats": "rabrl_jax.engine.sweep",
    "estimate_sweep": "rabrl_jax.engine.exact",
    "sweep": "rabrl_jax.engine.sweep",
    "Costmap": "rabrl_jax.nav.costmap",
    "costmap": "rabrl_jax.nav.costmap",
    "costmaps": "rabrl_jax.nav.costmap",
    "unobserved": "rabrl_jax.nav.costmap",
    "load_costmap": "rabrl_jax.nav.costmap_files",
    "save_costmap": "rabrl_jax.nav.costmap_files",
    "CVaRPlan": "rabrl_jax.nav.cvar_planner",
    "cvar_plan": "rabrl_jax.nav.cvar_planner",
    "PathEvaluator": "rabrl_jax.nav.evaluation",
    "WelchResult": "rabrl_jax.nav.metrics",
    "modified_hausdorff": "rabrl_jax.nav.metrics",
    "path_length": "rabrl_jax.nav.metrics",
    "risk": "rabrl_jax.nav.metrics",
    "welch_test": "rabrl_jax.nav.metrics",
    "PlanReport": "rabrl_jax.nav.monitor",
    "monitor_plan": "rabrl_jax.nav.monitor",
    "path_cost": "rabrl_jax.nav.planning",
    "plan": "rabrl_jax.nav.planning",
    "cvar_costmap": "rabrl_jax.nav.risk_layers",
    "save_risk_layers": "rabrl_jax.nav.risk_layers",
    "uncertainty_costmap": "rabrl_jax.nav.risk_layers",
    "Scenario": "rabrl_jax.scenarios",
    "TestCase": "rabrl_jax.scenarios",
    "load_scenario": "rabrl_jax.scenarios",
    "save_scenario": "rabrl_jax.scenarios",
    "village": "rabrl_jax.scenarios.village",
}
"""Each public name and the module that defines it (for a name in :data:`_SUBMODULES`, the
module itself)."""

_SUBMODULES = frozenset({"mcmc", "priors", "village"})
"""The names of :data:`_EXPORTS` that are modules, not names defined in a module."""


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'rabrl_jax' has no attribute {name!r}")
    loaded = importlib.import_module(module)
    value = loaded if name in _SUBMODULES else getattr(loaded, name)
    globals()[name] = value  # later lookups skip __getattr__
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


__version__ = "0.1.0"

__all__ = sorted(_EXPORTS)
