"""Figures of the pipeline: perception frames (with legends) and planned paths."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from perception.classes import CLASS_NAMES, N_CLASSES, TERRAIN_CLASSES
from perception.refine import Refinement, refine_label_image
from rabrl_jax.experiments.pipeline.config import MODELS, TERRAIN_NAMES

__all__ = ["CLASS_COLOURS", "DISCARDED", "figure_paths", "figure_segmentation", "palette"]

CLASS_COLOURS = np.array(
    [[60, 160, 50], [170, 160, 140], [70, 70, 80], [130, 180, 250], [170, 70, 50], [0, 0, 0]],
    dtype=np.uint8,
)
"""RGB of the ground-truth classes (grass, gravel, road, sky, building, unlabeled)."""

DISCARDED = np.array([255, 255, 255], dtype=np.uint8)
"""Pixels of discarded (noisy) labels in the refined panel: white, no label's colour."""


def palette(n: int, seed: int = 7) -> np.ndarray:
    """``[n, 3]`` uint8 label colours, mid-range so that none is white (discarded) or black."""
    return np.random.default_rng(seed).integers(30, 215, size=(max(n, 1), 3)).astype(np.uint8)


TERRAIN_FAMILIES = (
    (("water", "puddle", "pond", "stream"), ((40, 110, 220), (90, 160, 240))),
    (("snow", "ice"), ((225, 235, 250), (190, 205, 230))),
    (
        ("grass", "lawn", "clover", "moss", "heather", "turf", "meadow", "fern", "crop"),
        ((60, 160, 50), (140, 200, 70), (30, 100, 45), (170, 180, 60)),
    ),
    (
        ("road", "asphalt", "tarmac", "paving", "pavement", "concrete", "cobble", "sidewalk"),
        ((70, 80, 135), (130, 140, 190), (45, 50, 90), (160, 170, 215)),
    ),
    (
        ("gravel", "shingle", "pebble", "stone", "rock", "ballast", "sand"),
        ((205, 175, 110), (175, 145, 95), (230, 210, 160), (150, 120, 70)),
    ),
    (
        ("mud", "dirt", "soil", "earth", "mulch", "bark", "leaf", "litter", "needle", "peat"),
        ((140, 85, 35), (105, 55, 25), (185, 120, 55), (80, 40, 15)),
    ),
)
"""``(keywords, shades)``: the colours of a bag's terrains by what their names say (a name
containing a keyword takes its family's next shade, the families tried in this order), so
that grass reads green and water blue; none is the grey of a label without a terrain."""


def terrain_colours(names: Sequence[str]) -> np.ndarray:
    """``[K, 3]`` uint8 colours of terrains ``names``: the ground-truth classes' colours for
    the built-in terrains; else each name's family colour (:data:`TERRAIN_FAMILIES`, each
    further terrain of a family a shade of its own), and a palette colour for a name of no
    family (a bag's terrains)."""
    known = [TERRAIN_NAMES.index(n) if n in TERRAIN_NAMES else -1 for n in names]
    if all(k >= 0 for k in known):
        return CLASS_COLOURS[np.asarray(TERRAIN_CLASSES)[known]]
    out = palette(len(names), seed=3)
    used = [0] * len(TERRAIN_FAMILIES)
    for i, name in enumerate(names):
        low = str(name).lower()
        for f, (keys, shades) in enumerate(TERRAIN_FAMILIES):
            if any(k in low for k in keys) and used[f] < len(shades):
                out[i] = shades[used[f]]
                used[f] += 1
                break
    return out


def _refined_colours(refinement: Refinement, n_labels: int, names: Sequence[str]) -> np.ndarray:
    n_t = len(refinement.terrain_channels)
    pal = np.zeros((max(refinement.n_channels, 1), 3), dtype=np.uint8)
    if len(names) == refinement.n_terrains:
        terrain_rgb = terrain_colours(names)
    else:
        terrain_rgb = palette(refinement.n_terrains, seed=3)
    pal[:n_t] = terrain_rgb[refinement.terrain_channels]
    pal[n_t : refinement.n_channels] = palette(n_labels)[refinement.unmapped_labels]
    return pal


def _legend(
    ax, colours: Sequence[np.ndarray], labels: Sequence[str], title: str, ncol: int = 2
) -> None:
    from matplotlib.patches import Patch

    handles = [
        Patch(facecolor=np.asarray(c) / 255.0, edgecolor="k", lw=0.5, label=lab)
        for c, lab in zip(colours, labels, strict=True)
    ]
    ax.legend(
        facecolor="0.85",  # so that the white interval line shows
        handles=handles,
        title=title,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.02),
        ncol=ncol,
        fontsize=7,
        title_fontsize=8,
        frameon=False,
    )


PANEL_W = 3.0
"""Width of one panel of the segmentation figure, inches."""


def figure_segmentation(
    path: Path,
    rgb: Sequence[np.ndarray],
    gt: Sequence[np.ndarray] | None,
    labels: Sequence[np.ndarray],
    refinement: Refinement,
    n_labels: int,
    terrain_names: Sequence[str] = TERRAIN_NAMES,
) -> dict:
    """Frames, ground truth (a column only where ``gt`` is given), USSL labels and refined labels
    of (up to) three frames.

    Args:
        path: The PNG to write.
        rgb: ``[n, h, w, 3]`` frames to show (1 to 3).
        gt: ``[n, h, w]`` ground-truth classes, or None.
        labels: ``[n, h, w]`` USSL labels of the same frames.
        refinement: The refinement at the pipeline's ``epsilon``.
        n_labels: USSL labels.
        terrain_names: Names of the refinement's terrains.

    Returns:
        What was drawn: ``{"title": str, "panels": [titles of the first row], "legends":
        {legend title: [entry labels]}}``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(terrain_names)
    pal = palette(n_labels)
    ref_pal = _refined_colours(refinement, n_labels, names)
    n = len(labels)
    shown = sorted({int(v) for lab in labels for v in np.unique(lab)})
    rows = max(-(-len(shown) // 4), -(-(refinement.n_channels + 1) // 2), 3)
    legend_h = 0.35 + 0.16 * rows
    cols = 4 if gt is not None else 3  # a bag has no ground truth: no empty column for it
    row_h = PANEL_W * rgb[0].shape[0] / rgb[0].shape[1] + 0.45  # the frame's aspect + a title
    fig_h = row_h * n + legend_h + 0.5
    fig, axes = plt.subplots(n, cols, figsize=(PANEL_W * cols, fig_h), squeeze=False)
    for r in range(n):
        panels = [(rgb[r], "frame")]
        if gt is not None:
            panels.append((CLASS_COLOURS[gt[r]], "ground truth"))
        panels.append((pal[labels[r]], f"USSL ({n_labels} labels)"))
        ch = refine_label_image(labels[r], refinement)
        img = np.empty((*ch.shape, 3), dtype=np.uint8)
        img[:] = DISCARDED
        img[ch >= 0] = ref_pal[ch[ch >= 0]]
        panels.append((img, f"refined ({refinement.n_channels} channels)"))
        for ax, (im, title) in zip(axes[r], panels, strict=True):
            ax.imshow(im)
            ax.set_title(title, fontsize=9)
            ax.axis("off")
    last = axes[-1]
    if gt is not None:
        _legend(last[1], CLASS_COLOURS, CLASS_NAMES, "classes")
    _legend(last[-2], pal[shown], [f"L{m}" for m in shown], "USSL labels in these frames", 4)
    ref_names = [names[j] for j in refinement.terrain_channels] + [
        f"unmapped L{m}" for m in refinement.unmapped_labels
    ]
    _legend(
        last[-1],
        list(ref_pal[: refinement.n_channels]) + [DISCARDED],
        ref_names + ["discarded"],
        f"all {refinement.n_channels} refined channels",
    )
    fig.suptitle(
        f"Segmentation of {n} frames: USSL labels and the channels refined\nfrom the "
        f"per-terrain demonstrations (epsilon {refinement.epsilon:g})",
        fontsize=11,
    )
    # fixed margins, not tight_layout: the legends hang below the last row, and tight_layout
    # would squeeze every row (titles over the frame above) to fit them inside the axes' area
    fig.subplots_adjust(
        left=0.01,
        right=0.99,
        bottom=(legend_h + 0.1) / fig_h,
        top=1 - 0.75 / fig_h,
        wspace=0.05,
        hspace=0.45 / (row_h - 0.45),
    )
    drawn = {
        "title": fig.get_suptitle(),
        "panels": [ax.get_title() for ax in axes[0]],
        "legends": {
            lg.get_title().get_text(): [x.get_text() for x in lg.get_texts()]
            for ax in last
            if (lg := ax.get_legend()) is not None
        },
    }
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return drawn


def figure_paths(
    path: Path, terrain, passable, phi, names, runs, paths, experts, demos, resolution=1.0
) -> None:
    """True and perceived terrain with the demonstrations, expert and planned paths, in metres.

    ``resolution`` is the cell side in metres (the MDP grid's); the axes show ``x`` (columns)
    and ``y`` (rows) in metres from the map's origin.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    true_rgb = CLASS_COLOURS[np.clip(terrain, 0, N_CLASSES - 1)].copy()
    true_rgb[~passable] = (0, 0, 0)
    kc = sum(n in TERRAIN_NAMES for n in names)
    perc = np.zeros((*phi.shape[:2], 3), dtype=np.uint8)
    if kc:
        best = phi[..., :kc].argmax(-1)
        cls = np.array([TERRAIN_CLASSES[TERRAIN_NAMES.index(n)] for n in names[:kc]])
        perc = CLASS_COLOURS[cls[best]].copy()
        perc[phi[..., :kc].sum(-1) <= 0] = (255, 255, 255)
    perc[~passable] = (0, 0, 0)
    res = float(resolution)
    H, W = passable.shape
    extent = (0.0, W * res, 0.0, H * res)
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.2))
    styles = {"expert": ("w", "-"), "rabrl": ("m", "--"), "maxent": ("y", ":")}

    def xy(cells):  # cell centres in metres
        return (cells[:, 1] + 0.5) * res, (cells[:, 0] + 0.5) * res

    for ax, img, title in (
        (axes[0], true_rgb, "true terrain"),
        (axes[1], perc, "perceived terrain (the reward basis)"),
    ):
        ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")
        ax.set_title(title)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        for d in demos:
            ax.plot(*xy(d), color="c", lw=1, alpha=0.7)
        for k in range(len(runs)):
            for name, cells in (("expert", experts[k]),) + tuple((m, paths[m][k]) for m in MODELS):
                col, ls = styles[name]
                ax.plot(*xy(cells), color=col, ls=ls, lw=1.5)
    handles = [
        Patch(color=CLASS_COLOURS[TERRAIN_CLASSES[i]] / 255, label=TERRAIN_NAMES[i])
        for i in range(len(TERRAIN_NAMES))
    ]
    handles += [
        Patch(color="k", label="obstacle"),
        Patch(facecolor="w", edgecolor="0.5", label="no terrain seen (perceived panel)"),
        Line2D([], [], color="c", lw=1, label="demonstrations"),
    ]
    handles += [
        Line2D([], [], color=c, ls=ls, lw=1.5, label=f"{name} path")
        for name, (c, ls) in styles.items()
    ]
    # a grey legend box, so that the white expert path shows
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=9, facecolor="0.8")
    fig.suptitle(f"demonstrations, expert and planned paths ({len(runs)} runs)")
    fig.tight_layout(rect=(0, 0.13, 1, 1))
    fig.savefig(path, dpi=80)
    plt.close(fig)


UNMAPPED_COLOUR = (110, 110, 110)
"""Cells whose strongest channel is a label without a terrain (RABRL is averse to them)."""


def figure_terrain_map(
    path: Path,
    phi: np.ndarray,
    channels: Sequence[str],
    terrain_names: Sequence[str],
    resolution: float,
    origin: tuple[float, float],
    track: np.ndarray,
    intervals: Sequence[tuple[str, np.ndarray]],
) -> dict:
    """The refined terrain map of a bag run: each cell's strongest reward channel, the
    robot's track and the demonstration intervals, in the map frame's metres.

    Args:
        path: The PNG to write.
        phi: ``[H, W, D]`` reward channels (``features.npz``'s ``phi``): the terrains first,
            then the unmapped labels; a cell with no channel was never seen.
        channels: ``D`` channel names.
        terrain_names: All terrain names of the plan (one colour each, in this order).
        resolution: Cell side, metres.
        origin: ``(x, y)`` of the map's lower-left corner, metres.
        track: ``[T, 2]`` robot positions, metres.
        intervals: ``(terrain, [T_k, 2] positions)`` of each demonstration interval.

    Returns:
        What was drawn: ``{"title": str, "legend": [entry labels], "cells": {legend entry:
        number of cells}}``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    names = list(terrain_names)
    pal = terrain_colours(names)  # as in the segmentation figure's refined panel
    colours = np.array(
        [pal[names.index(c)] if c in names else UNMAPPED_COLOUR for c in channels], np.uint8
    )
    seen = np.any(phi != 0, axis=-1)
    best = np.argmax(phi, axis=-1)
    img = np.full((*phi.shape[:2], 3), 255, np.uint8)
    img[seen] = colours[best[seen]]
    H, W = phi.shape[:2]
    ox, oy = (float(v) for v in origin)
    res = float(resolution)
    extent = (ox, ox + W * res, oy, oy + H * res)
    aspect = H / max(W, 1)
    fig, ax = plt.subplots(figsize=(9, min(max(9 * aspect, 3.5), 12) + 1.6))
    ax.imshow(img, origin="lower", extent=extent, interpolation="nearest")
    ax.plot(track[:, 0], track[:, 1], color="k", lw=1, label="robot track")
    for terrain, xy in intervals:
        if len(xy):
            ax.plot(xy[:, 0], xy[:, 1], color="k", lw=6, solid_capstyle="butt")
            ax.plot(xy[:, 0], xy[:, 1], color="w", lw=3.5, solid_capstyle="butt")
            ax.annotate(
                terrain,
                xy[len(xy) // 2],
                xytext=(0, 9),
                textcoords="offset points",
                ha="center",
                fontsize=7,
                bbox={"boxstyle": "round,pad=0.2", "fc": "w", "ec": "0.3", "lw": 0.5},
            )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    counts: dict[str, int] = {}
    handles = []
    for j, name in enumerate(names):
        n = int(np.sum(seen & np.isin(best, [i for i, c in enumerate(channels) if c == name])))
        counts[name] = n
        handles.append(Patch(facecolor=pal[j] / 255, edgecolor="k", lw=0.5, label=name))
    unmapped = [i for i, c in enumerate(channels) if c not in names]
    counts["label without a terrain (unknown)"] = int(np.sum(seen & np.isin(best, unmapped)))
    counts["never seen"] = int(np.sum(~seen))
    handles += [
        Patch(facecolor=np.array(UNMAPPED_COLOUR) / 255, label="label without a terrain (unknown)"),
        Patch(facecolor="w", edgecolor="0.5", label="never seen"),
        Line2D([], [], color="k", lw=1, label="robot track"),
        Line2D([], [], color="w", lw=3.5, label="demonstration interval (its terrain named)"),
    ]
    ax.legend(
        facecolor="0.85",  # so that the white interval line shows
        handles=handles,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.1),
        ncol=3,
        fontsize=8,
        edgecolor="none",
    )
    title = "refined terrain map: each cell's strongest channel, the track and the demonstrations"
    ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80, bbox_inches="tight")
    plt.close(fig)
    return {"title": title, "legend": [h.get_label() for h in handles], "cells": counts}
