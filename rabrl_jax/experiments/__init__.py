"""The experiments of the navigation layer, runnable from the ``rabrl`` command.

``village`` (§8), ``perception_sim`` (§9.3), ``pipeline`` (§10), ``cvar_and_queries``
(§11: CVaR plans against the entropy rule, active demonstration queries) and
``risk_layers_report`` (§11.1: planners on the posterior's CVaR layer) and ``operator_loop``
(§11.2: update vs refit per active-learning round, questions vs demonstrations). Each module has a
``run(...)`` (or ``main(argv)``) that writes its tables and figures into an output folder;
each is also runnable as ``python -m rabrl_jax.experiments.NAME``. The modules are imported on
first use (PEP 562), so that ``rabrl --help`` does not load the perception stack.
"""

import importlib

__all__ = [
    "cvar_and_queries",
    "operator_loop",
    "perception_sim",
    "pipeline",
    "risk_layers_report",
    "village",
]


def __getattr__(name):
    if name in __all__:
        return importlib.import_module(f"rabrl_jax.experiments.{name}")
    raise AttributeError(f"module 'rabrl_jax.experiments' has no attribute {name!r}")
