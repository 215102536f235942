"""Stages shared by the rendered and the bag pipeline: refinement, reward basis, models."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perception.refine import Refinement, refine_labels, terrain_feature_map
from rabrl_jax.experiments.pipeline.config import MODELS, SEG_EPSILONS, PipelineConfig

__all__ = [
    "ModelFit",
    "evidence_notes",
    "evidence_rows",
    "fit_models",
    "label_classes",
    "refine_all",
    "reward_basis",
    "solver_dtype",
]


def label_classes(joint: np.ndarray) -> np.ndarray:
    """Ground-truth class of each label: the class it overlaps most (-1 for empty labels)."""
    j = np.asarray(joint)
    return np.where(j.sum(axis=0) > 0, j.argmax(axis=0), -1)


def evidence_rows(refinement: Refinement, terrain_names: Sequence[str]) -> list[dict]:
    """One row per label with demonstration evidence: its share of evidence per terrain
    (``rho``, in %), its purity (the largest share), entropy and what the refinement did
    with it (``mapped to T``, ``unmapped: evidence split``, ``unmapped: disputed by the
    map`` (step 8 of :func:`perception.refine.refine_labels`), ``discarded: noisy`` or, for a
    label with too little evidence that took the nearest terrain prototype, ``adopted by
    features: T``; such a label without evidence shows ``-`` for its shares).

    A user without ground truth sees here which labels are doubtful: a label whose evidence
    splits between terrains is not mapped to any of them.
    """
    r = refinement

    def pct(x: float) -> str:
        return "-" if np.isnan(x) else f"{100 * x:.0f}"

    rows = []
    for m in np.flatnonzero(r.has_evidence | r.adopted):
        row: dict = {"label": f"L{m}"}
        for j, name in enumerate(terrain_names):
            row[f"{name} %"] = pct(r.rho[m, j])
        row["purity %"] = pct(r.purity[m])
        row["entropy"] = "-" if np.isnan(r.entropy[m]) else f"{r.entropy[m]:.2f}"
        if r.adopted[m]:
            fate = f"adopted by features: {terrain_names[int(r.assignment[m])]}"
        elif r.discarded[m]:
            fate = "discarded: noisy"
        elif r.doubtful[m]:
            fate = "unmapped: evidence split"
        elif r.disputed is not None and r.disputed[m]:
            fate = "unmapped: disputed by the map"
        else:
            fate = f"mapped to {terrain_names[int(r.assignment[m])]}"
        row["refined"] = fate
        rows.append(row)
    return rows


def refine_all(
    evidence: np.ndarray, epsilon: float, reverse: bool = False, **kwargs
) -> dict[float, Refinement]:
    """Refinements (§9.2) at the pipeline's ``epsilon`` and the table's ``SEG_EPSILONS``."""
    eps = sorted(set(SEG_EPSILONS) | {epsilon}, reverse=reverse)
    return {e: refine_labels(evidence, e, **kwargs) for e in eps}


def reward_basis(
    shares: np.ndarray, refinement: Refinement, factor: int, max_unmapped: int
) -> tuple[np.ndarray, list[int]]:
    """Refined feature maps on the MDP grid (stage 5).

    Args:
        shares: ``[M, rows, cols]`` label shares on the projection grid.
        refinement: The refinement at the pipeline's ``epsilon``.
        factor: Block size of the MDP cells in projection cells.
        max_unmapped: Most unmapped channels kept.

    Returns:
        ``(phi [H, W, D], unmapped)``: the terrain channels of the refinement, then the kept
        unmapped channels; ``unmapped`` lists the label of each kept unmapped channel (the
        last one also holds the labels beyond ``max_unmapped``, if any).
    """
    fm = terrain_feature_map(shares, refinement)  # [rows, cols, Kc + U]
    rows, cols, d = fm.shape
    hh, ww = -(-rows // factor), -(-cols // factor)
    pad = np.zeros((hh * factor, ww * factor, d))
    pad[:rows, :cols] = fm
    coarse = pad.reshape(hh, factor, ww, factor, d).mean(axis=(1, 3))
    kc = len(refinement.terrain_channels)
    mass = coarse[..., kc:].sum(axis=(0, 1))
    order = [int(i) for i in np.argsort(-mass, kind="stable") if mass[i] > 0]
    keep = order[: int(max_unmapped)]
    rest = order[int(max_unmapped) :]
    un = [coarse[..., kc + i] for i in keep]
    if rest and un:
        un[-1] = un[-1] + sum(coarse[..., kc + i] for i in rest)
    phi = np.concatenate([coarse[..., :kc]] + [u[..., None] for u in un], axis=-1)
    return phi, [int(refinement.unmapped_labels[i]) for i in keep]


def solver_dtype():
    """``float64`` when JAX runs with x64 enabled, else ``float32``."""
    import jax
    import jax.numpy as jnp

    return jnp.float64 if bool(jax.config.jax_enable_x64) else jnp.float32


@dataclass(frozen=True, eq=False)
class ModelFit:
    """RABRL and maxent weights learned from the demonstrations (stage 6).

    Attributes:
        step_cost: The step cost of both models.
        rabrl: ``[D]`` risk-averse weights at ``epsilon``.
        maxent: ``[D]`` maxent weights.
        entropy: ``[D]`` normalised entropy of each weight's posterior marginal.
        mean: ``[D]`` posterior mean weights.
        epsilon: RABRL's acceptable risk.
        posterior_seconds: Time of the exact posterior.
        maxent_seconds: Time of the baseline.
        space_size: ``|W|^D``.
        posterior: The exact posterior (one beta) the RABRL weights come from, or ``None``.
    """

    step_cost: float
    rabrl: np.ndarray
    maxent: np.ndarray
    entropy: np.ndarray
    mean: np.ndarray
    epsilon: float
    posterior_seconds: float
    maxent_seconds: float
    space_size: int
    posterior: object = None

    def weights(self, model: str) -> np.ndarray:
        """``[D]`` weights of ``model`` (``"rabrl"`` or ``"maxent"``)."""
        if model not in MODELS:
            raise ValueError(f"unknown model {model!r}; expected one of {MODELS}")
        return self.rabrl if model == "rabrl" else self.maxent


def fit_models(mdp, demos, cfg: PipelineConfig) -> ModelFit:
    """RABRL (modified uniform prior, risk-averse weights) and the maxent baseline."""
    import rabrl_jax as rj
    from rabrl_jax.engine.baseline import maxent_irl

    space = rj.RewardSpace(cfg.values, mdp.num_features)
    c = rj.default_step_cost(mdp, space, cfg.beta)
    t0 = time.perf_counter()
    post = rj.discrete_posterior(
        mdp, demos, space, beta=cfg.beta, prior=rj.priors.modified_uniform(), step_cost=c
    )
    t1 = time.perf_counter()
    w_b = maxent_irl(
        mdp,
        demos,
        beta=cfg.beta,
        step_cost=c,
        bounds=(min(cfg.values), max(cfg.values)),
        num_steps=cfg.maxent_steps,
    )
    t2 = time.perf_counter()
    return ModelFit(
        step_cost=float(c),
        rabrl=np.asarray(rj.risk_averse_weights(post, cfg.epsilon), np.float64),
        maxent=np.asarray(w_b, np.float64),
        entropy=np.asarray(post.entropy()),
        mean=np.asarray(post.mean()),
        epsilon=float(cfg.epsilon),
        posterior_seconds=t1 - t0,
        maxent_seconds=t2 - t1,
        space_size=int(space.size),
        posterior=post,
    )


def evidence_notes(channels: Sequence[str], fit: ModelFit) -> list[str]:
    """Plain-language warnings about what the demonstrations could not decide (§5).

    RABRL keeps a weight only where its marginal's entropy is at most ``1 - epsilon``; above
    that it falls back to ``min(W)``. When that happens to every terrain, the terrains are
    not ranked at all, and the output must say so rather than print equal weights.
    """
    thr = 1.0 - fit.epsilon
    terr = [i for i, c in enumerate(channels) if not c.startswith("unmapped")]
    if not terr:
        return ["no terrain channel reached the map: the weights rank nothing"]
    high = [i for i in terr if not fit.entropy[i] <= thr]
    ent = ", ".join(f"{channels[i]} {fit.entropy[i]:.2f}" for i in terr)
    if len(high) == len(terr):
        return [
            f"entropy of every terrain above the threshold 1 - epsilon = {thr:g} ({ent}): "
            "RABRL cannot rank the terrains and gives each the lowest weight; add "
            "demonstrations that choose between terrains"
        ]
    if high:
        names = ", ".join(channels[i] for i in high)
        return [
            f"too little evidence for {names} (entropy above {thr:g}; {ent}): RABRL gives "
            f"{'it' if len(high) == 1 else 'them'} the lowest weight"
        ]
    return []
