"""``rabrl pipeline``: unlabeled images to risk-averse costmaps (§9.5, 9.6, 10).

    rabrl pipeline rendered [--out results/pipeline] [--small] [--seed 0] [--frames N]
    rabrl pipeline BAG --camera cam.yaml --terrains terrains.yaml [--out DIR]
        [--image-topic T] [--camera-info-topic T] [--pose-topic T | --tf WORLD:ROBOT]
        [--every N] [--max-frames N] [--start SEC] [--end SEC] [--salvage] [--alpha 0.1]

``rendered`` runs :mod:`rabrl_jax.experiments.pipeline` on the renderer's drive: USSL,
projection, refinement from per-terrain demonstrations, RABRL and the maxent baseline,
costmaps, plans and the modified Hausdorff distance to an expert; it writes the tables
(Markdown + CSV) and figures (PNG) into ``--out`` and prints the weight, Hausdorff and
segmentation tables.

A ROS bag (a ROS1 ``.bag``, a ROS2 bag folder, a bare ``.mcap`` or ``.db3``) runs the
perception and reward stages on the bag's images and poses, streamed (bounded memory); see
``docs/rosbags.md`` for the YAML files and the options. Times count from the bag's start.
Beside the costmaps it writes the posterior's risk layers ``costmap_cvar`` (each cell's
``CVaR_alpha`` cost at ``--alpha``) and ``costmap_uncertainty`` (the entropy of each cell's
cost), see ``docs/beyond.md``.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from rabrl_jax import experiments
from rabrl_jax.cli.shared import add_progress_option

RENDERED = "rendered"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "pipeline",
        help="images -> USSL -> refinement -> RABRL / maxent -> costmaps -> plans",
        description=(
            "The combined pipeline (§10): unsupervised scene labeling of an image stream "
            "(the built-in rendered drive, or a ROS bag), label refinement from per-terrain "
            "demonstrations, reward learning (RABRL with the modified uniform prior at "
            "epsilon 0.8, and the maxent baseline), costmaps and planning."
        ),
    )
    p.add_argument("source", help=f"'{RENDERED}' (the built-in rendered drive) or a ROS bag path")
    p.add_argument("--out", default="results/pipeline", help="output folder (results/pipeline)")
    p.add_argument("--small", action="store_true", help="reduced settings (seconds, for tests)")
    p.add_argument("--seed", type=int, default=None, help="rendered: seed of the planning runs (0)")
    p.add_argument(
        "--frames", type=int, default=None, help="rendered: frames along the drive (80; --small 24)"
    )
    p.add_argument("--beta", type=float, default=None, help="demonstrator confidence (1)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    b = p.add_argument_group("ROS bags (see docs/rosbags.md)")
    b.add_argument("--camera", default=None, help="camera YAML: mounting (+ intrinsics)")
    b.add_argument("--terrains", default=None, help="demonstration intervals YAML")
    b.add_argument("--image-topic", default=None, help="image topic (default: the only one)")
    b.add_argument(
        "--camera-info-topic",
        default=None,
        help="CameraInfo topic (default: the one in the image topic's namespace)",
    )
    b.add_argument("--pose-topic", default=None, help="PoseStamped / Odometry / ...WithCovariance")
    b.add_argument(
        "--tf",
        default=None,
        metavar="WORLD:ROBOT",
        help="poses from the TF tree (default without a pose topic: map or odom : base_link)",
    )
    b.add_argument("--every", type=int, default=1, metavar="N", help="use every N-th image (1)")
    b.add_argument("--max-frames", type=int, default=None, metavar="N", help="stop after N")
    b.add_argument("--start", type=float, default=None, metavar="SEC", help="from the bag start")
    b.add_argument("--end", type=float, default=None, metavar="SEC", help="from the bag start")
    b.add_argument(
        "--salvage", action="store_true", help="read the readable part of a damaged recording"
    )
    b.add_argument(
        "--alpha",
        type=float,
        default=None,
        help="CVaR level in (0, 1] of the costmap_cvar risk layer written beside the costmaps "
        "(0.1)",
    )
    add_progress_option(p)
    p.set_defaults(run=run)


def _bag_options(args):
    return experiments.pipeline.BagOptions(
        image_topic=args.image_topic,
        pose_topic=args.pose_topic,
        camera_info_topic=args.camera_info_topic,
        tf=args.tf,
        every=args.every,
        max_frames=args.max_frames,
        start=args.start,
        end=args.end,
        salvage=args.salvage,
    )


BAG_ONLY = (
    ("camera", None),
    ("terrains", None),
    ("image_topic", None),
    ("camera_info_topic", None),
    ("pose_topic", None),
    ("tf", None),
    ("every", 1),
    ("max_frames", None),
    ("start", None),
    ("end", None),
    ("salvage", False),
    ("alpha", None),
)


def _bag_only_flags(args) -> list[str]:
    """The ROS bag options given on the command line (refused for the rendered drive)."""
    return [
        "--" + name.replace("_", "-")
        for name, default in BAG_ONLY
        if getattr(args, name, default) != default
    ]


def run(args) -> int:
    exp = experiments.pipeline
    if args.source == RENDERED and (flags := _bag_only_flags(args)):
        raise ValueError(
            f"{', '.join(flags)}: for a ROS bag only; the rendered drive has its own camera, "
            "terrains and poses (rabrl pipeline BAG --camera CAMERA.yaml --terrains ...)"
        )
    if args.frames is not None and args.frames < 2:
        raise ValueError(f"--frames must be at least 2, got {args.frames}")
    if args.beta is not None and not args.beta > 0:
        raise ValueError(f"--beta must be positive, got {args.beta}")
    if args.alpha is not None and not (0.0 < args.alpha <= 1.0):
        raise ValueError(f"--alpha must be in (0, 1], got {args.alpha}")
    bag = args.source != RENDERED
    cfg = exp.bag_config(args.small) if bag else exp.default_config(args.small)
    if args.beta is not None:
        cfg = replace(cfg, beta=args.beta)
    if args.alpha is not None:
        cfg = replace(cfg, alpha=args.alpha)
    if args.source == RENDERED:
        if args.frames is not None:
            cfg = replace(cfg, frames=args.frames)
        res = exp.run(
            args.out,
            cfg,
            seed=args.seed or 0,
            figures=not args.no_figures,
            verbose=not args.no_progress,
        )
    else:
        bag = Path(args.source)
        if not bag.exists():
            raise FileNotFoundError(
                f"no such bag: {bag} (use '{RENDERED}' for the built-in rendered drive)"
            )
        if args.frames is not None:
            raise ValueError("--frames is for the rendered drive; for a bag use --max-frames")
        if args.seed is not None:  # run_bag takes no seed: it was ignored, silently
            raise ValueError("--seed is for the rendered drive's planning runs, not a bag")
        if args.camera is None or args.terrains is None:
            raise ValueError("a bag needs --camera CAMERA.yaml and --terrains TERRAINS.yaml")
        res = exp.run_bag(
            args.out,
            bag,
            camera_yaml=args.camera,
            terrains_yaml=args.terrains,
            config=cfg,
            options=_bag_options(args),
            figures=not args.no_figures,
            verbose=not args.no_progress,
        )
    exp.print_summary(res)
    print(f"wrote {args.out} in {res.seconds:.1f} s")
    return 0
