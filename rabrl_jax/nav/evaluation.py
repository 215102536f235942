"""Planning test cases on the costmap of a weight vector and judging the paths (§7).

:class:`PathEvaluator` is what a sweep (:func:`rabrl_jax.sweep`, ``evaluate=``) calls for
each ``(beta, epsilon)`` cell's weights: the costmap :func:`rabrl_jax.nav.costmap.costmap`,
the least-cost path :func:`rabrl_jax.nav.planning.plan` of every test case, and its risk
(3.15) and length (:mod:`rabrl_jax.nav.metrics`).
"""

from __future__ import annotations

import numpy as np

from rabrl_jax.nav import metrics
from rabrl_jax.nav.costmap import costmap
from rabrl_jax.nav.planning import plan

__all__ = ["PathEvaluator"]


class PathEvaluator:
    """Risk and length of the planned path of every test case under a weight vector.

    Args:
      mdp: the :class:`rabrl_jax.GridMDP` whose features define the costmap and the risk.
      tests: test cases, each with ``start`` and ``goal`` cells ``(row, col)`` (and optionally
        a ``name``), e.g. a scenario's ``tests``.
      dangerous: index of the dangerous feature for the risk (3.15).
      reference: ``R_ref`` of the costmap (pass ``max(W)`` to compare weight vectors; ``None``
        uses the best reward on the map).

    Raises:
      ValueError: on no tests, a bad feature index, or a start or goal off the map or on an
        obstacle.
    """

    def __init__(self, mdp, tests, dangerous: int, reference: float | None = None):
        tests = list(tests)
        if not tests:
            raise ValueError("tests is empty")
        if dangerous is None:
            raise ValueError("tests need the dangerous feature (dangerous=index) for the risk")
        if not isinstance(dangerous, int | np.integer) or not 0 <= dangerous < mdp.num_features:
            raise ValueError(
                f"dangerous={dangerous!r} is not a feature index (D={mdp.num_features})"
            )
        H, W = mdp.shape
        for k, t in enumerate(tests):
            for what in ("start", "goal"):
                r, c = (int(v) for v in getattr(t, what))
                if not (0 <= r < H and 0 <= c < W) or not mdp.passable_np[r, c]:
                    raise ValueError(f"test {k}: {what} {(r, c)} is off the map or an obstacle")
        self.mdp = mdp
        self.tests = tests
        self.dangerous = int(dangerous)
        self.reference = None if reference is None else float(reference)
        self.names = tuple(str(getattr(t, "name", f"test{k}")) for k, t in enumerate(tests))

    def __call__(self, weights) -> tuple[np.ndarray, np.ndarray]:
        """``(risk [T], path length [T] in metres)`` of the least-cost paths under ``weights
        [D]`` on the costmap ``max(R_ref - w . phi, 0) + 1`` (§7)."""
        cost = costmap(self.mdp, weights, reference=self.reference)
        risk = np.empty(len(self.tests))
        length = np.empty(len(self.tests))
        for k, t in enumerate(self.tests):
            cells = plan(cost, tuple(t.start), tuple(t.goal))
            risk[k] = metrics.risk(cells, self.mdp.features_np, self.dangerous)
            length[k] = metrics.path_length(cells, self.mdp.resolution)
        return risk, length
