"""The perception path on the evaluation suite's drives: terrain right on seen cells.

Each drive of :mod:`perception_suite` (rendered by :mod:`perception_drives`, a renderer of its
own, not :mod:`perception.render`)
is written as a ROS2 MCAP bag with ``CameraInfo`` and odometry, plus the camera YAML
(mounting only) and the terrains YAML (intervals from the true terrain under the robot) a
user would write, and run through the bag pipeline exactly as ``rabrl pipeline bag`` does
(USSL -> projection -> refinement -> terrain channels; no reward demonstrations, so no
reward learning). The perceived map (``phi``) is scored per MDP cell against the true
terrain at the cell's centre, on the cells the camera saw:

Each seen cell (any channel > 0) is *right*, *unknown* or *wrong*: its guess is the
largest terrain channel when that outweighs the unmapped channels, else unknown. On a
terrain the drive's terrain intervals include, a cell is right when the guess is the true
terrain; on a terrain no interval drives on (seen beside the route only: no label can be
mapped to it, §9.2), a cell left unknown is right (correct-unknown: RABRL is then averse
to it) and one painted as any terrain is wrong. Per terrain the three shares are printed
as ``right/unknown/wrong`` (wrong: painted as a terrain it is not; on a driven terrain the
three add up to 100, on a never-driven one right is unknown); a drive's shares are over
all its seen cells.

Eleven groups: the tuning drives (0-3), the first held-out drives (4-7), the second (8-12,
``--set fresh``), the third (13-16, ``--set third``), the fourth (17-20, ``--set unseen``),
the fifth (21-26, ``--set fifth``), the sixth (27-32, ``--set sixth``), the seventh (33-38,
``--set seventh``), the eighth (39-44, ``--set eighth``) and the ninth (45-50, ``--set
ninth``), each reported once and since looked at while later defaults were chosen (``--set
chosen``, or ``all``: drives 0-50); and the tenth held-out drives (51-56, ``--set tenth``:
written before the next change of the defaults, run once with the defaults unchanged, to
report them, and looked at since). A change of the defaults after that needs drives of its
own, written before it. Each group's mean and worst terrain, and the mean time per frame
of the bag run, are printed at the end.

    python benchmarks/bench_perception_drives.py [--set tuning|held-out|fresh|third|
        unseen|fifth|sixth|seventh|eighth|ninth|tenth|chosen|all] [--frames N] [--only I,J]
        [--out DIR]
        [--ussl key=value ...] [--purity P] [--adopt-within D] [--adopt-mapped yes|no]
        [--adopt-z Z|none] [--fine-span M|none] [--max-above S|none] [--min-colocated C|none]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

import perception_drives as pd  # noqa: E402
import perception_suite as ps  # noqa: E402

GROUPS = {
    "tuning": ps.TUNING,
    "held-out": ps.HELD_OUT,
    "fresh": ps.FRESH,
    "third": ps.THIRD,
    "unseen": ps.UNSEEN,
    "fifth": ps.FIFTH,
    "sixth": ps.SIXTH,
    "seventh": ps.SEVENTH,
    "eighth": ps.EIGHTH,
    "ninth": ps.NINTH,
    "tenth": ps.TENTH,
}


def write_drive(spec: pd.DriveSpec, folder: Path):
    """Render ``spec`` and write its bag, camera YAML and terrains YAML into ``folder``."""
    from perception.camera import PinholeCamera
    from rabrl_jax.experiments.pipeline.rendered_bag import terrain_intervals, write_bag

    images, poses, cam, world, _ = pd.render_suite_drive(spec)
    folder.mkdir(parents=True, exist_ok=True)
    intr = PinholeCamera(
        cam.width, cam.height, cam.f, cam.f, (cam.width - 1) / 2, (cam.height - 1) / 2
    )
    bag = write_bag(folder / "drive", images, poses, intr, spec.dt)
    cam_yaml = folder / "camera.yaml"
    cam_yaml.write_text(
        yaml.safe_dump(
            {
                "mount_height": cam.mount_height,
                "mount_x": cam.mount_x,
                "pitch_deg": float(spec.pitch),
            }
        )
    )
    under = world.terrain_at(poses[:, :2])
    times = np.arange(len(poses)) * spec.dt
    intervals = terrain_intervals(under, times, world.names)
    if not intervals:  # a drive cut short by --frames: no run of one terrain is long enough
        raise SystemExit(
            f"{spec.name}: {len(poses)} frames give no terrain interval (a run of one terrain "
            "needs 7 frames: 3 kept, 2 trimmed at each end); use more --frames"
        )
    terr = folder / "terrains.yaml"
    terr.write_text(yaml.safe_dump({"terrains": intervals}))
    return bag, cam_yaml, terr, world


def score(phi: np.ndarray, channels: list[str], resolution: float, origin, world,
          driven=None) -> dict:  # fmt: skip
    """Right, unknown and wrong on the seen cells (see the module docstring).

    ``driven``: the terrains with a terrain interval (default: every terrain of the world);
    on a terrain no interval drives on, a cell left unknown is right (correct-unknown)."""
    h, w, _ = phi.shape
    cx = origin[0] + (np.arange(w) + 0.5) * resolution
    cy = origin[1] + (np.arange(h) + 0.5) * resolution
    gx, gy = np.meshgrid(cx, cy)
    truth = world.terrain_at(np.stack([gx.ravel(), gy.ravel()], 1)).reshape(h, w)
    terr = [i for i, c in enumerate(channels) if c in world.names]
    un = [i for i, c in enumerate(channels) if c not in world.names]
    seen = phi.sum(-1) > 0
    guess = np.full((h, w), -1)
    if terr:
        tm = phi[..., terr]
        idx = np.asarray([world.names.index(channels[i]) for i in terr])[tm.argmax(-1)]
        known = tm.max(-1) > (phi[..., un].max(-1) if un else 0.0)
        guess = np.where(known, idx, -1)
    driven = set(world.names if driven is None else driven)
    undriven = np.isin(truth, [j for j, n in enumerate(world.names) if n not in driven])
    unknown = seen & (guess < 0)
    ok = seen & np.where(undriven, guess < 0, guess == truth)
    wrong = seen & ~ok & (guess >= 0)  # painted as a terrain it is not
    per, rows = {}, {}
    for j, name in enumerate(world.names):
        m = seen & (truth == j)
        if m.any():
            per[name] = float(ok[m].mean())
            rows[name] = (per[name], float(unknown[m].mean()), float(wrong[m].mean()),
                          name not in driven)  # fmt: skip
    n = max(int(seen.sum()), 1)
    return {
        "seen": int(seen.sum()), "right": float(ok.sum() / n),
        "unknown": float(unknown.sum() / n), "wrong": float(wrong.sum() / n),
        "per": per, "rows": rows,
    }  # fmt: skip


def run_drive(spec: pd.DriveSpec, folder: Path, config, keep: bool = False) -> dict:
    """Write, run and score one drive; with ``keep``, also the run's ``result``
    (:class:`BagResult`, its ``stages`` the intermediates) and the drive's ``world``."""
    from rabrl_jax.experiments.pipeline.bag import run_bag

    t0 = time.perf_counter()
    bag, cam_yaml, terr, world = write_drive(spec, folder)
    t1 = time.perf_counter()
    res = run_bag(
        folder / "run", bag, camera_yaml=cam_yaml, terrains_yaml=terr, config=config,
        figures=False,
    )  # fmt: skip
    t2 = time.perf_counter()
    with np.load(folder / "run" / "features.npz", allow_pickle=False) as z:
        resolution, origin = float(z["resolution"]), z["origin"]
    with open(terr) as fh:
        driven = list(yaml.safe_load(fh)["terrains"])
    out = score(res.phi, res.channels, resolution, origin, world, driven)
    out.update(
        name=spec.name,
        labels=res.n_labels,
        channels=res.channels,
        render_s=t1 - t0,
        run_s=t2 - t1,
        ms_per_frame=1000 * (t2 - t1) / max(res.frames, 1),
    )
    if keep:
        out.update(result=res, world=world)
    return out


def _parse_overrides(items):
    out = {}
    for it in items or []:
        k, v = it.split("=", 1)
        out[k] = yaml.safe_load(v)
    return out


def _config(args):
    """The bag settings with the command line's overrides."""
    from rabrl_jax.experiments.pipeline.config import bag_config

    def opt(v):
        return yaml.safe_load(v.replace("none", "null"))

    cfg = bag_config(False)
    over = _parse_overrides(args.ussl)
    if over:
        cfg = replace(cfg, ussl=replace(cfg.ussl, **over))
    if args.purity is not None:
        cfg = replace(cfg, min_purity=args.purity)
    if args.adopt_within is not None:
        cfg = replace(cfg, adopt_within=args.adopt_within)
    if args.adopt_mapped is not None:
        cfg = replace(cfg, adopt_mapped=args.adopt_mapped == "yes")
    for name in ("adopt_z", "fine_span", "max_above", "min_colocated", "max_match"):
        if getattr(args, name) is not None:
            cfg = replace(cfg, **{name: opt(getattr(args, name))})
    if args.ussl_ranges is not None:
        r = opt(args.ussl_ranges)
        cfg = replace(cfg, ussl_ranges=None if r is None else tuple(float(x) for x in r))
    return cfg


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--set", choices=tuple(GROUPS) + ("chosen", "all"), default="all",
        help="drives: one group, or 'chosen' / 'all' (drives 0-50, all but 'tenth')",
    )  # fmt: skip
    p.add_argument("--frames", type=int, default=None, help="frames per drive (default: spec)")
    p.add_argument("--out", default="results/perception_drives")
    p.add_argument("--only", default=None, help="comma-separated drive indices")
    p.add_argument("--ussl", nargs="*", help="USSLConfig overrides key=value")
    p.add_argument("--purity", type=float, default=None, help="min_purity (default: bag's)")
    p.add_argument("--adopt-within", type=float, default=None, help="adopt_within (default: bag's)")
    p.add_argument("--adopt-mapped", choices=("yes", "no"), default=None)
    p.add_argument("--adopt-z", default=None, help="adopt_z (z of the reach), or 'none'")
    p.add_argument("--fine-span", default=None, help="fine_span in metres, or 'none'")
    p.add_argument("--max-above", default=None, help="max_above in [0, 1], or 'none'")
    p.add_argument("--min-colocated", default=None, help="min_colocated in [0, 1], or 'none'")
    p.add_argument("--max-match", default=None, help="max_match (> 0), or 'none'")
    p.add_argument(
        "--ussl-ranges", default=None,
        help="ussl_ranges: USSL's range bin edges in metres as [2,4,8], or 'none'",
    )  # fmt: skip
    args = p.parse_args(argv)
    sets = dict(
        GROUPS,
        chosen=ps.SUITE[:51],
        all=ps.SUITE[:51],
    )
    drives = sets[args.set]
    if args.only:
        drives = [ps.SUITE[int(i)] for i in args.only.split(",")]
    cfg = _config(args)
    print(
        f"# perception drives: {platform.node()} {platform.processor()} ussl={cfg.ussl} "
        f"min_purity={cfg.min_purity} adopt_within={cfg.adopt_within} "
        f"adopt_mapped={cfg.adopt_mapped} adopt_z={cfg.adopt_z} fine_span={cfg.fine_span} "
        f"max_above={cfg.max_above} min_colocated={cfg.min_colocated} "
        f"ussl_ranges={cfg.ussl_ranges} max_match={cfg.max_match}"
    )
    rows = []
    for spec in drives:
        if args.frames:
            spec = replace(spec, frames=args.frames)
        k = [s.name for s in ps.SUITE].index(spec.name)
        part = next(g for g, members in GROUPS.items() if spec.name in [m.name for m in members])
        r = run_drive(spec, Path(args.out) / spec.name.replace(" ", "_"), cfg)
        per = ", ".join(
            f"{n}{' (never driven)' if nd else ''} {100 * a:.1f}/{100 * u:.1f}/{100 * b:.1f}"
            for n, (a, u, b, nd) in r["rows"].items()
        )
        print(
            f"| {k} {r['name']} ({part}) | {100 * r['right']:.1f} / {100 * r['unknown']:.1f} / "
            f"{100 * r['wrong']:.1f} % | {per} | {r['labels']} | {r['ms_per_frame']:.0f} ms |",
            flush=True,
        )
        rows.append((part, r))
    for part in GROUPS:
        rs = [r for q, r in rows if q == part]
        if rs:
            worst = min(v for r in rs for v in r["per"].values())
            mean = np.mean([r["right"] for r in rs])
            unk = np.mean([r["unknown"] for r in rs])
            bad = np.mean([r["wrong"] for r in rs])
            ms = np.mean([r["ms_per_frame"] for r in rs])
            print(
                f"{part}: mean right {100 * mean:.1f} % (unknown {100 * unk:.1f}, wrong "
                f"{100 * bad:.1f}), worst terrain {100 * worst:.1f} %, {ms:.0f} ms per frame"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
