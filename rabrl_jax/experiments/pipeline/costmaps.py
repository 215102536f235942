"""Costmaps of the bag path: cells the camera never saw are unknown, not free (SPEC 7)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rabrl_jax.experiments.pipeline.config import MODELS, PipelineConfig
from rabrl_jax.experiments.pipeline.stages import ModelFit

__all__ = ["save_costmaps", "unknown_cells"]


def unknown_cells(mdp) -> np.ndarray:
    """``[H, W]`` passable cells the camera never saw (all reward features zero)."""
    try:
        from rabrl_jax import unobserved
    except ImportError:  # TODO(issue 12): drop once rabrl_jax.unobserved is on main
        phi = np.asarray(mdp.features_np)
        return np.asarray(mdp.passable_np, bool) & ~np.any(phi != 0, axis=-1)
    return np.asarray(unobserved(mdp), bool)


def save_costmaps(out: Path, mdp, fit: ModelFit, cfg: PipelineConfig, unknown, origin) -> None:
    """Both models' costmaps, unknown cells as unknown (255) at the cost of ``min(W)``."""
    from rabrl_jax.nav.costmap import costmap, save_costmap

    res = float(mdp.resolution)
    for m in MODELS:
        w = fit.weights(m)
        try:
            cost = costmap(
                mdp,
                w,
                c_min=1.0,
                reference=max(cfg.values),
                unknown=unknown,
                unknown_reward=min(cfg.values),
            )
            save_costmap(out / f"costmap_{m}", cost, resolution=res, origin=origin, unknown=unknown)
        except TypeError:  # TODO(issue 12): the costmap API without unknown cells
            cost = costmap(mdp, w, c_min=1.0, reference=max(cfg.values))
            cost = np.where(unknown, np.nan, cost)  # NaN is written as unknown (255)
            save_costmap(out / f"costmap_{m}", cost, resolution=res, origin=origin)
