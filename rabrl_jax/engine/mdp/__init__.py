"""Grid MDP and the maximum-entropy demonstrator model (docs/method.md sections 1-2).

The package is split by concept:

- :mod:`~rabrl_jax.engine.mdp.spec`: the types that cross ``jit`` (:class:`Dynamics`,
  :class:`SolveSpec`, :class:`ValueResult`) and the ``-inf`` stand-ins;
- :mod:`~rabrl_jax.engine.mdp.bellman`: the soft Bellman operator's array kernels;
- :mod:`~rabrl_jax.engine.mdp.grid`: moves, :class:`GridMDP`, the reward map;
- :mod:`~rabrl_jax.engine.mdp.solver`: soft value iteration (the registry of solvers
  :data:`SOLVERS` with their tolerance, cap and sub-batch rules, :class:`SolverOptions`, the
  dispatcher, the log-space solver, the breadth-first reachability), with
  :mod:`~rabrl_jax.engine.mdp.convergence` (the stopping rule),
  :mod:`~rabrl_jax.engine.mdp.linear` (the linear domain and its Jacobi solver) and
  :mod:`~rabrl_jax.engine.mdp.line` (the line Gauss-Seidel solver);
- :mod:`~rabrl_jax.engine.mdp.forward`: the policy and the forward visitation pass;
- :mod:`~rabrl_jax.engine.mdp.likelihood`: demonstrations as arrays, the log-likelihood and
  its adjoint ``custom_vjp``;
- :mod:`~rabrl_jax.engine.mdp.pairs`: many weight vectors' log-likelihoods, their (vector,
  goal) solves in sub-batches of fixed width (one program for every goal count);
- :mod:`~rabrl_jax.engine.mdp.evaluate`: the model evaluated for users (validated inputs,
  warnings).
"""

from rabrl_jax.engine.mdp.evaluate import (
    PRECISION_RTOL,
    check_solves,
    expected_feature_counts,
    log_likelihood,
    soft_values,
    state_visitation,
)
from rabrl_jax.engine.mdp.forward import FORWARD_BLOCK, forward_visitation, log_policy
from rabrl_jax.engine.mdp.grid import (
    MOVES_4,
    MOVES_8,
    GridMDP,
    available_moves,
    bucket,
    device_array,
    device_arrays,
    goal_masks,
    move_edges,
    moves,
    reward_map,
)
from rabrl_jax.engine.mdp.likelihood import (
    DemoArrays,
    LikelihoodResult,
    as_demo_list,
    batch_log_likelihood,
    demo_arrays,
    demo_count_bucket,
    demo_length_bucket,
    demo_log_likelihood,
    demo_log_likelihood_plain,
    demo_log_likelihood_result,
    demo_log_likelihood_warm,
    pad_demo_arrays,
)
from rabrl_jax.engine.mdp.solver import (
    JACOBI_SUB_BATCH_BYTES,
    LOG_BLOCK,
    METHODS,
    SCALED_BLOCK,
    SOLVERS,
    SUB_BATCH_BYTES,
    Solver,
    SolverOptions,
    compiler_options,
    goal_reach,
    goal_reach_host,
    reach_graph,
    soft_value_iteration,
    solver_for,
)
from rabrl_jax.engine.mdp.spec import CAP_MARGIN, NEG, REACH, Dynamics, SolveSpec, ValueResult

__all__ = [
    "FORWARD_BLOCK",
    "CAP_MARGIN",
    "PRECISION_RTOL",
    "JACOBI_SUB_BATCH_BYTES",
    "LOG_BLOCK",
    "METHODS",
    "MOVES_4",
    "MOVES_8",
    "NEG",
    "REACH",
    "SCALED_BLOCK",
    "SOLVERS",
    "SUB_BATCH_BYTES",
    "DemoArrays",
    "Dynamics",
    "GridMDP",
    "LikelihoodResult",
    "SolveSpec",
    "Solver",
    "SolverOptions",
    "ValueResult",
    "as_demo_list",
    "available_moves",
    "check_solves",
    "compiler_options",
    "demo_arrays",
    "batch_log_likelihood",
    "demo_log_likelihood",
    "demo_log_likelihood_plain",
    "demo_log_likelihood_result",
    "demo_log_likelihood_warm",
    "demo_count_bucket",
    "demo_length_bucket",
    "pad_demo_arrays",
    "bucket",
    "device_array",
    "device_arrays",
    "expected_feature_counts",
    "forward_visitation",
    "goal_masks",
    "move_edges",
    "goal_reach",
    "goal_reach_host",
    "reach_graph",
    "log_likelihood",
    "log_policy",
    "moves",
    "reward_map",
    "soft_value_iteration",
    "soft_values",
    "solver_for",
    "state_visitation",
]
