"""How the MCMC samplers get the log-likelihood gradient (§2).

The gradient is feature matching, computed by the adjoint ``custom_vjp`` of
:func:`rabrl_jax.engine.mdp.demo_log_likelihood` (one forward visitation per goal in the
backward pass). It was compared with ``jax.grad`` through a fixed ``K``-sweep ``fori_loop``
(``SolverOptions(horizon=K)``) by ``python benchmarks/bench_mcmc.py --grad-only``; the table is
in ``docs/benchmarks.md`` and the figures in :data:`GRADIENT_FIGURES`. The adjoint was kept:
faster, far less memory, and no choice of ``K``.
"""

from __future__ import annotations

from typing import Any

__all__ = ["GRADIENT_FIGURES"]

GRADIENT_FIGURES: dict[str, Any] = {
    "command": "python benchmarks/bench_mcmc.py --grad-only",
    "machine": "CPU, 2 cores shared (load average ~7), jax 0.10.2, float32, D=3",
    "64x64": dict(
        K=150,
        adjoint_ms=23.4,
        unrolled_ms=275.5,
        adjoint_temp_mib=2.47,
        unrolled_temp_mib=113.0,
        max_grad_diff=3.6e-4,
    ),
    "128x128": dict(
        K=290,
        adjoint_ms=653.6,
        unrolled_ms=2300.7,
        adjoint_temp_mib=9.63,
        unrolled_temp_mib=872.1,
        max_grad_diff=2.4e-3,
    ),
    "kept": "custom_vjp (adjoint)",
}
"""Gradient comparison: adjoint ``custom_vjp`` vs ``jax.grad`` unrolled (``docs/benchmarks.md``)."""
