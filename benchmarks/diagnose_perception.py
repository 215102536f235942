"""Where the perception path fails on one drive of the evaluation suite: features, labels, mapping.

For drive ``K`` of :mod:`perception_suite`, with the bag path's USSL settings:

1. **Features.** USSL is fitted once; every local model gets the pixel-weighted mean of
   its superpixels' features under both extractors (the Lab ``ColourTextureFeatures`` and
   ``InvariantFeatures``, on the same superpixels). A nearest-centroid classifier with the
   true terrains (centroids of the local models at least 80 % one terrain, each block
   scaled by its within-terrain variance) scores each feature set and each block alone:
   if it cannot separate two terrains, no clustering can.
2. **Labels.** The purity of the local models, of the components of the pruned global
   graph and of the global labels (after small components are folded into the nearest
   large one and the label merge), and the pixels of each USSL label per true terrain.
3. **Mapping.** Every label mapped to its true majority terrain (an oracle refinement):
   the share of the seen 1 m cells (12 m range) and of the pixels that are then right. If
   this is low, refinement is not what fails.

    python benchmarks/diagnose_perception.py K [--frames N] [--features concat|invariant]
        [--ussl key=value ...]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

import perception_drives as pd  # noqa: E402
import perception_suite as ps  # noqa: E402


def _oracle(f, w, y, ok, classes, blocks) -> tuple[float, dict]:
    """Pixel-weighted nearest-centroid accuracy, blocks scaled by within-class variance."""
    from perception.ussl.features import _column_weights
    from perception.ussl.labels import block_variances

    v = block_variances(f[ok], w[ok], y[ok], blocks)
    wc = _column_weights(blocks, v)
    cent = np.stack(
        [np.average(f[ok & (y == c)], axis=0, weights=w[ok & (y == c)]) for c in classes]
    )
    d = (((f[:, None, :] - cent[None]) ** 2) * wc).sum(-1)
    pred = np.asarray(classes)[d.argmin(1)]
    per = {
        c: float((w * (pred == c))[ok & (y == c)].sum() / w[ok & (y == c)].sum()) for c in classes
    }
    return float((w * (pred == y))[ok].sum() / w[ok].sum()), per


def _fit(images, truth, k_t: int, cfg, extra):
    """Fit USSL; per local model its pixels per true terrain ``[Q, K + 1]`` (the last
    column: above the horizon) and its mean features under each of ``extra``."""
    from perception.ussl import StreamFitter

    fitter = StreamFitter(cfg, cfg.extractor(), keep_nodes=True)
    joints, feats, sizes, segs = [], [], [], []
    for img, cls in zip(images, truth, strict=True):
        sp = fitter.add_image(img)
        j = np.zeros((sp.n, k_t + 1))
        np.add.at(j, (sp.segments.ravel(), np.where(cls >= 0, cls, k_t).ravel()), 1)
        joints.append(j)
        feats.append([e(img, sp.segments, sp.n) for e in extra])
        sizes.append(sp.sizes.astype(float))
        segs.append(sp)
    model, local, graph = fitter.finish()
    q = local.features.shape[0]
    comp = np.zeros((q, k_t + 1))
    mf = [np.zeros((q, e.dim)) for e in extra]
    for k, s in enumerate(local.starts):
        fr = range(int(s), min(int(s) + cfg.window, len(images)))
        nm = local.node_model[k]
        np.add.at(comp, nm, np.concatenate([joints[t] for t in fr]))
        wt = np.concatenate([sizes[t] for t in fr])[:, None]
        for i in range(len(extra)):
            np.add.at(mf[i], nm, wt * np.concatenate([feats[t][i] for t in fr]))
    return model, graph, segs, comp, [m / comp.sum(1)[:, None] for m in mf]


def _mapping_oracle(labels, truth, poses, cam, world, n_l: int, names) -> None:
    """Print the pixels and seen 1 m cells right when each label takes its true majority
    terrain."""
    from perception.camera import MapGrid, PinholeCamera, ground_rays, project_labels

    k_t = len(world.names)
    joint = np.zeros((n_l, k_t + 1))
    for lab, cls in zip(labels, truth, strict=True):
        np.add.at(joint, (lab.ravel(), np.where(cls >= 0, cls, k_t).ravel()), 1)
    print(f"3. USSL labels ({n_l}) of the stream's superpixels, pixels per true terrain:")
    for m in np.flatnonzero(joint.sum(1)):
        t = joint[m].sum()
        big = [j for j in range(k_t + 1) if joint[m, j] >= 0.03 * t]
        mix = ", ".join(f"{names[j]} {100 * joint[m, j] / t:.0f}" for j in big)
        print(f"   L{m}: {int(t):8d} px: {mix}")
    best = joint[:, :k_t].argmax(1)
    pix = {names[j]: joint[best == j, j].sum() / joint[:, j].sum() for j in range(k_t)}
    intr = PinholeCamera(cam.width, cam.height, cam.f, cam.f, (cam.width - 1) / 2,
                         (cam.height - 1) / 2, mount_height=cam.mount_height,
                         mount_x=cam.mount_x, pitch=cam.pitch)  # fmt: skip
    rays = ground_rays(intr, max_range=12.0)
    lo = np.floor(poses[:, :2].min(0) - 12.0)
    cols, rows = (int(v) for v in np.ceil(poses[:, :2].max(0) + 12.0 - lo))
    grid = MapGrid(rows, cols, 1.0, float(lo[0]), float(lo[1]))
    counts = np.zeros((n_l, rows, cols), dtype=np.int64)
    for lab, pose in zip(labels, poses, strict=True):
        counts = project_labels(lab, rays, pose, grid, n_l, counts)
    gx, gy = np.meshgrid(lo[0] + np.arange(cols) + 0.5, lo[1] + np.arange(rows) + 0.5)
    true_cell = world.terrain_at(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(rows, cols)
    seen = counts.sum(0) > 0
    guess = np.stack([counts[best == j].sum(0) for j in range(k_t)]).argmax(0)
    right = (guess == true_cell) & seen
    per = ", ".join(
        f"{names[j]} {100 * right[seen & (true_cell == j)].mean():.1f}"
        for j in range(k_t) if (seen & (true_cell == j)).any()
    )  # fmt: skip
    print("4. every label mapped to its true majority terrain:")
    print("   pixels right: " + ", ".join(f"{k} {100 * v:.1f}" for k, v in pix.items()))
    print(f"   seen cells right: {100 * right.sum() / seen.sum():.1f} % ({per})")


def main(argv=None) -> int:
    from perception.ussl import ColourTextureFeatures, InvariantFeatures
    from rabrl_jax.experiments.pipeline.config import BAG_USSL

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("drive", type=int)
    p.add_argument("--frames", type=int, default=60)
    p.add_argument("--features", choices=("concat", "invariant"), default=BAG_USSL.features)
    p.add_argument("--ussl", nargs="*", help="USSLConfig overrides key=value")
    args = p.parse_args(argv)
    spec = replace(ps.SUITE[args.drive], frames=args.frames)
    images, poses, cam, world, truth = pd.render_suite_drive(spec)
    names = list(world.names) + ["sky"]
    k_t = len(world.names)
    over = {k: yaml.safe_load(v) for k, v in (it.split("=", 1) for it in args.ussl or [])}
    cfg = replace(BAG_USSL, features=args.features, **over)
    extra = (ColourTextureFeatures(), InvariantFeatures())
    model, graph, segs, comp, mf = _fit(images, truth, k_t, cfg, extra)
    q = comp.shape[0]
    w = comp.sum(1)
    y = comp.argmax(1)
    ok = comp.max(1) / w >= 0.8
    classes = sorted(set(y[ok].tolist()))
    print(f"drive {args.drive} {spec.name}, {args.frames} frames, features={args.features}")
    print(
        f"local models: {q}, {100 * w[ok].sum() / w.sum():.1f} % of pixels in models >= 80 % pure"
    )
    print("1. nearest-centroid oracle on the local models (pixel-weighted):")
    for ext, f in zip(extra, mf, strict=True):
        blocks = ext.blocks()
        acc, per = _oracle(f, w, y, ok, classes, blocks)
        print(f"   {type(ext).__name__}: {100 * acc:.1f} % (" + ", ".join(
            f"{names[c]} {100 * v:.1f}" for c, v in per.items()) + ")")  # fmt: skip
        for lo, hi in blocks:
            acc, _ = _oracle(f[:, lo:hi], w, y, ok, classes, ((0, hi - lo),))
            print(f"     block [{lo}:{hi}] alone: {100 * acc:.1f} %")
    print("2. purity (pixel-weighted share of a group's pixels in its largest terrain):")
    for what, group in (
        ("local models", np.arange(q)),
        ("components of the pruned graph", graph.component),
        ("global labels (after the fold and the label merge)", graph.label_of_model),
    ):
        g = np.zeros((int(group.max()) + 1, k_t + 1))
        np.add.at(g, group, comp)
        print(f"   {what}: {len(g)}, {100 * g.max(1).sum() / g.sum():.1f} %")
    labels = [model.classify_superpixels(sp) for sp in segs]
    _mapping_oracle(labels, truth, poses, cam, world, model.n_labels, names)
    return 0


if __name__ == "__main__":
    sys.exit(main())
