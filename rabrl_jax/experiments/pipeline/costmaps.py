"""Costmaps of the bag path: cells the camera never saw are unknown, not free (§7)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rabrl_jax.experiments.pipeline.config import MODELS, PipelineConfig
from rabrl_jax.experiments.pipeline.stages import ModelFit

__all__ = ["save_costmaps", "unknown_cells"]


def unknown_cells(mdp) -> np.ndarray:
    """``[H, W]`` passable cells the camera never saw (all reward features zero)."""
    from rabrl_jax.nav.costmap import unobserved

    return np.asarray(unobserved(mdp), bool)


def save_costmaps(out: Path, mdp, fit: ModelFit, cfg: PipelineConfig, unknown, origin) -> None:
    """Both models' costmaps; unknown cells cost what ``min(W)`` costs and are written as
    unknown (255). Beside them, from RABRL's posterior (when ``fit`` holds it), its risk layers
    ``costmap_cvar`` (each cell's ``CVaR_alpha`` cost at ``cfg.alpha``) and
    ``costmap_uncertainty`` (the entropy of each cell's cost, 0 sure .. 99 maximal), at the
    resolution and origin of ``mdp`` (the bag path builds it with ``origin``)."""
    from rabrl_jax.nav.costmap import costmap
    from rabrl_jax.nav.costmap_files import save_costmap
    from rabrl_jax.nav.risk_layers import save_risk_layers

    res = float(mdp.resolution)
    for m in MODELS:
        cost = costmap(
            mdp,
            fit.weights(m),
            c_min=1.0,
            reference=max(cfg.values),
            unknown=unknown,
            unknown_reward=min(cfg.values),
        )
        save_costmap(out / f"costmap_{m}", cost, resolution=res, origin=origin, unknown=unknown)
    if fit.posterior is not None:
        save_risk_layers(out, mdp, fit.posterior, alpha=cfg.alpha, unknown=unknown)
