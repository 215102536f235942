"""Grid MDP and the maximum-entropy demonstrator model (docs/method.md sections 1-2).

The package is split by concept:

- :mod:`~rabrl_jax.engine.mdp.grid`: moves, :class:`SolverOptions`, :class:`Dynamics`,
  :class:`SolveSpec`, :class:`GridMDP`, the reward map;
- :mod:`~rabrl_jax.engine.mdp.solver`: soft value iteration (the dispatcher, the log-space
  solver, the breadth-first reachability), with :mod:`~rabrl_jax.engine.mdp.convergence` (the
  stopping rule), :mod:`~rabrl_jax.engine.mdp.linear` (the linear domain and its Jacobi solver)
  and :mod:`~rabrl_jax.engine.mdp.line` (the line Gauss-Seidel solver);
- :mod:`~rabrl_jax.engine.mdp.forward`: the policy and the forward visitation pass;
- :mod:`~rabrl_jax.engine.mdp.likelihood`: demonstrations as arrays, the log-likelihood and
  its adjoint ``custom_vjp``;
- :mod:`~rabrl_jax.engine.mdp.api`: the user functions.
"""

from rabrl_jax.engine.mdp.api import (
    PRECISION_RTOL,
    check_solves,
    expected_feature_counts,
    log_likelihood,
    soft_values,
    state_visitation,
)
from rabrl_jax.engine.mdp.forward import FORWARD_BLOCK, forward_visitation, log_policy
from rabrl_jax.engine.mdp.grid import (
    CAP_MARGIN,
    METHODS,
    MOVES_4,
    MOVES_8,
    NEG,
    REACH,
    Dynamics,
    GridMDP,
    SolverOptions,
    SolveSpec,
    available_moves,
    goal_masks,
    move_edges,
    moves,
    reward_map,
)
from rabrl_jax.engine.mdp.legacy import HARD_BLOCK
from rabrl_jax.engine.mdp.likelihood import (
    DemoArrays,
    LikelihoodResult,
    as_demo_list,
    demo_arrays,
    demo_log_likelihood,
    demo_log_likelihood_plain,
    demo_log_likelihood_warm,
)
from rabrl_jax.engine.mdp.ops import ValueResult
from rabrl_jax.engine.mdp.solver import (
    LOG_BLOCK,
    SCALED_BLOCK,
    goal_reach,
    soft_value_iteration,
)

__all__ = [
    "FORWARD_BLOCK",
    "CAP_MARGIN",
    "PRECISION_RTOL",
    "HARD_BLOCK",
    "LOG_BLOCK",
    "METHODS",
    "MOVES_4",
    "MOVES_8",
    "NEG",
    "REACH",
    "SCALED_BLOCK",
    "DemoArrays",
    "Dynamics",
    "GridMDP",
    "LikelihoodResult",
    "SolveSpec",
    "SolverOptions",
    "ValueResult",
    "as_demo_list",
    "available_moves",
    "check_solves",
    "demo_arrays",
    "demo_log_likelihood",
    "demo_log_likelihood_plain",
    "demo_log_likelihood_warm",
    "expected_feature_counts",
    "forward_visitation",
    "goal_masks",
    "move_edges",
    "goal_reach",
    "log_likelihood",
    "log_policy",
    "moves",
    "reward_map",
    "soft_value_iteration",
    "soft_values",
    "state_visitation",
]
