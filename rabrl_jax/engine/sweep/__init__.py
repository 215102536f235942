"""Sweeps over ``beta`` and ``epsilon`` on large reward spaces, on every device, resumable.

:func:`sweep` computes the exact posterior (§4) for every ``beta`` in one batched pass
over the ``[B * N]`` axis of (beta, weight vector) pairs, then the marginals, entropies and
risk-averse weights (§5) for every ``(beta, epsilon)`` cell. ``epsilon`` does not change
the posterior, so the epsilon axis costs no value iteration (:meth:`SweepResult.select` gives
weights for further epsilons at no cost either). Given an ``evaluate`` callable (e.g.
:class:`rabrl_jax.nav.evaluation.PathEvaluator` over a scenario's test cases), it also plans
on the costmap of each cell's weights and reports the risk and path length (§7).

The package, one concept a module:

- :mod:`~rabrl_jax.engine.sweep.run`: :func:`sweep` as stages (prepare, open the store, solve
  this process's chunks, wait for the others', summarise), on the pipeline it shares with
  :func:`rabrl_jax.discrete_posterior` (:mod:`rabrl_jax.engine.exact`: checks, plan and guard
  rails of :mod:`rabrl_jax.engine.budget`, the batched solve, assembly);
- :mod:`~rabrl_jax.engine.sweep.result`: :class:`SweepResult` and :class:`SweepStats`;
- :mod:`~rabrl_jax.engine.sweep.store`: the atomic, resumable chunk store and its format.

Devices
-------
The ``[B * N]`` axis is cut into chunks sized from a memory budget per device, and each chunk
is split across all local devices by :func:`rabrl_jax.engine.devices.batch_map` (``jax.shard_map``
over a 1-D ``Mesh`` with axis ``"batch"``; each device runs its own while-loops, no
collectives). On CPU, ask for one host device per core before JAX starts::

    import rabrl_jax
    rabrl_jax.use_host_devices(2)          # before the first JAX computation
    res = rabrl_jax.sweep(mdp, demos, space, betas=..., epsilons=..., prior=...)

Measured timings are in ``docs/benchmarks.md``.

Nothing lost
------------
With ``store=DIR`` every finished chunk is written atomically (temporary file, ``fsync``,
``os.replace``) beside a manifest holding a hash of everything the chunks depend on (map,
demonstrations, reward space, step cost, solver description, dtype; see
:mod:`rabrl_jax.engine.sweep.store`). A sweep that is interrupted (Ctrl-C, ``kill -9``, a crash,
a lost node) and started again with the same inputs loads the finished chunks and computes only
the rest; the result is exactly equal to an uninterrupted run.
A store made with other inputs is refused, naming what differs.
Every stored row records its beta, so a later sweep with more or other betas (and the same step
cost: pass ``step_cost=`` explicitly, since by default it follows the largest beta) solves only
the new betas. The prior, the epsilons and the test cases are applied after the likelihoods and
are not part of the hash: the same store serves sweeps that differ only in those.

Several hosts
-------------
The store is also how several processes (hosts) share a sweep: each process computes the chunks
``k`` with ``k % num_processes == process_index`` on its own local devices, writes them to a
store on a shared file system, waits for the others' chunks, and assembles the same result.
With ``jax.distributed`` the process index and count come from JAX::

    # on every host (here host i of 4), with the store on a shared file system:
    import jax, rabrl_jax
    jax.distributed.initialize(coordinator_address="host0:1234", num_processes=4, process_id=i)
    res = rabrl_jax.sweep(mdp, demos, space, betas=betas, epsilons=eps, prior=prior,
                          store="/shared/sweeps/run1")

(on SLURM or Cloud TPU ``jax.distributed.initialize()`` finds these by itself). Without
``jax.distributed`` pass ``processes=(i, n)`` explicitly, e.g. from a job array index (on the
command line: ``rabrl sweep ... --store /shared/run1 --process i/n``). Chunk
sizes come from each host's memory budget and device count, so use the same on every host. A
host that dies loses only its unfinished chunks: start it again (or any process with
``processes=(0, 1)``) to finish them.

The same sweep started twice or more on one store without ``processes`` (two terminals, two
jobs) does not solve any chunk twice: the first takes the chunks in order, the others in
reverse; each skips what the others have saved and claims a chunk before solving it, leaving
the chunks another has claimed to it (yard, 51 chunks, three at once: 26 + 5 + 20 solved and
the same ``sweep.csv``; two on village-small before the claims: 51 + 33 of 82).
"""

from rabrl_jax.engine.budget import DEFAULT_THROUGHPUT, ExecutionSettings, SweepEstimate
from rabrl_jax.engine.exact import estimate_sweep
from rabrl_jax.engine.sweep.result import SweepResult, SweepStats
from rabrl_jax.engine.sweep.run import Evaluator, input_key, sweep
from rabrl_jax.engine.sweep.store import ChunkStore, StoreMismatch

__all__ = [
    "DEFAULT_THROUGHPUT",
    "ChunkStore",
    "Evaluator",
    "StoreMismatch",
    "ExecutionSettings",
    "SweepEstimate",
    "SweepResult",
    "SweepStats",
    "estimate_sweep",
    "input_key",
    "sweep",
]
