"""Rendered drives written as ROS bags, and the perceived map scored against the truth (§9.6).

:func:`write_drive_bag` renders a drive and writes it as a bag with the YAML files a user
would write; :func:`write_second_drive` does so for the second test drive (footage that is
not the first renderer's): :func:`perception.scenes.second_scene` seen with
:data:`perception.scenes.EVENING_LOOK`
(procedural textures, dry grass, warm evening light, vignetting, sensor noise) from
:func:`perception.scenes.second_camera` (0.6 m high, 90 degrees): a forward drive road ->
grass -> gravel, written as a ROS2 MCAP bag with ``CameraInfo`` and odometry, plus the
camera (mounting only) and terrains YAML a user would write. :func:`terrain_accuracy`
scores the perceived map against the true terrain on the cells the camera saw.

    python -m rabrl_jax.experiments.pipeline.rendered_bag --out results/second_drive [--small]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from perception.classes import CLASS_NAMES

__all__ = ["main", "terrain_accuracy", "write_bag", "write_drive_bag", "write_second_drive"]

_NS = 1_000_000_000
BASE = 1_700_000_000 * _NS


def terrain_intervals(ter: np.ndarray, times: np.ndarray, names=CLASS_NAMES, trim: int = 2):
    """Terrain intervals ``{name: [[a, b], ...]}`` (seconds) of the terrains YAML from the
    true terrain ``ter [N]`` under the robot at frame times ``times [N]``: each run of one
    terrain less ``trim`` frames at both ends, when at least 3 frames remain."""
    out: dict[str, list] = {}
    start = 0
    for k in range(1, len(ter) + 1):
        if k == len(ter) or ter[k] != ter[start]:
            a, b = start + trim, k - 1 - trim
            if b - a >= 2:
                name = names[int(ter[start])]
                out.setdefault(name, []).append([float(times[a]), float(times[b])])
            start = k
    return out


def write_second_drive(
    folder: str | Path, frames: int = 120, size: tuple[int, int] = (160, 120), dt: float = 0.5
) -> tuple[Path, Path, Path]:
    """Render the second drive and write the bag ``drive2``, ``camera.yaml``, ``terrains.yaml``.

    Returns:
        ``(bag, camera_yaml, terrains_yaml)``.
    """
    from perception.scenes import EVENING_LOOK, second_camera, second_drive, second_scene

    scene, cam, poses = second_scene(), second_camera(*size), second_drive(frames)
    return write_drive_bag(folder, scene, cam, poses, EVENING_LOOK, dt, [32, 128])


def write_drive_bag(folder, scene, cam, poses, look, dt: float, map_size) -> tuple:
    """Render ``poses`` of ``scene`` and write a ROS2 MCAP bag (image, CameraInfo, odometry),
    a mounting-only camera YAML and the terrains YAML (terrain intervals from the true
    terrain under the robot, the whole drive as one reward demonstration).

    Returns:
        ``(bag, camera_yaml, terrains_yaml)``.
    """
    from perception.render import render_drive

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    rgb, _ = render_drive(scene, cam, poses, look)
    bag = write_bag(out / "drive2", rgb, poses, cam, dt)
    return (bag, *_write_yamls(out, scene, cam, poses, dt, map_size))


def write_bag(bag: str | Path, images: np.ndarray, poses: np.ndarray, cam, dt: float) -> Path:
    """Write frames and poses as a ROS2 MCAP bag: ``/front/image_raw`` (``rgb8``),
    ``/front/camera_info`` (the intrinsics of ``cam``: ``width``, ``height``, ``fx``, ``fy``,
    ``cx``, ``cy``) and ``/odom``, one frame every ``dt`` seconds. An existing bag folder
    of that name is replaced.

    Args:
        bag: The bag folder to write.
        images: ``[N, h, w, 3]`` uint8 RGB frames.
        poses: ``[N, 3]`` robot poses ``(x, y, yaw)``.
        cam: The camera (intrinsics only are written).
        dt: Seconds between frames.

    Returns:
        The bag folder.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    t = store.types
    bag = Path(bag)
    if bag.exists():
        import shutil

        shutil.rmtree(bag)

    def header(ns, frame):
        stamp = t["builtin_interfaces/msg/Time"](sec=ns // _NS, nanosec=ns % _NS)
        return t["std_msgs/msg/Header"](stamp=stamp, frame_id=frame)

    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        ci = w.add_connection("/front/image_raw", "sensor_msgs/msg/Image", typestore=store)
        cc = w.add_connection("/front/camera_info", "sensor_msgs/msg/CameraInfo", typestore=store)
        co = w.add_connection("/odom", "nav_msgs/msg/Odometry", typestore=store)
        k = np.array([cam.fx, 0, cam.cx, 0, cam.fy, cam.cy, 0, 0, 1], dtype=float)
        roi = t["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        )
        info = t["sensor_msgs/msg/CameraInfo"](
            header=header(BASE, "front"), height=cam.height, width=cam.width,
            distortion_model="plumb_bob", d=np.zeros(5), k=k, r=np.eye(3).ravel(),
            p=np.zeros(12), binning_x=0, binning_y=0, roi=roi,
        )  # fmt: skip
        w.write(cc, BASE, store.serialize_cdr(info, "sensor_msgs/msg/CameraInfo"))
        vec = t["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        for i, (img, (x, y, yaw)) in enumerate(zip(images, poses, strict=True)):
            ns = BASE + int(round(i * dt * _NS))
            pose = t["geometry_msgs/msg/Pose"](
                position=t["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                orientation=t["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2))
                ),
            )
            odom = t["nav_msgs/msg/Odometry"](
                header=header(ns, "odom"), child_frame_id="base_link",
                pose=t["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=t["geometry_msgs/msg/TwistWithCovariance"](
                    twist=t["geometry_msgs/msg/Twist"](linear=vec, angular=vec),
                    covariance=np.zeros(36),
                ),
            )  # fmt: skip
            w.write(co, ns, store.serialize_cdr(odom, "nav_msgs/msg/Odometry"))
            im = t["sensor_msgs/msg/Image"](
                header=header(ns, "front"), height=cam.height, width=cam.width, encoding="rgb8",
                is_bigendian=0, step=3 * cam.width, data=np.ascontiguousarray(img).reshape(-1),
            )  # fmt: skip
            w.write(ci, ns, store.serialize_cdr(im, "sensor_msgs/msg/Image"))
    return bag


def _write_yamls(out: Path, scene, cam, poses, dt: float, map_size) -> tuple[Path, Path]:
    """The mounting-only camera YAML and the terrains YAML a user would write."""
    import yaml

    cam_yaml = out / "camera.yaml"
    cam_yaml.write_text(
        yaml.safe_dump(
            {
                "mount_height": float(cam.mount_height),
                "mount_x": float(cam.mount_x),
                "pitch_deg": float(np.rad2deg(cam.pitch)),
            },
            sort_keys=False,
        )
    )
    r, c, _ = scene.grid.world_to_cell(poses[:, :2])
    ter = np.asarray(scene.terrain)[r, c]
    times = np.arange(len(poses)) * dt
    terr_yaml = out / "terrains.yaml"
    plan = {
        "terrains": terrain_intervals(ter, times),
        "reward_demos": [[0.0, float(times[-1])]],
        "map": {"resolution": 0.5, "origin": [0.0, 0.0], "size": list(map_size)},
    }
    terr_yaml.write_text(yaml.safe_dump(plan, sort_keys=False))
    return cam_yaml, terr_yaml


def terrain_accuracy(phi: np.ndarray, channels: list[str], resolution: float, scene=None) -> dict:
    """Share of the seen cells whose most likely perceived terrain is the true one.

    Args:
        phi: ``[H, W, D]`` reward basis of the bag run (origin ``(0, 0)``).
        channels: Its channel names (terrain names, then ``unmapped ...``).
        resolution: MDP cell size (m).
        scene: The true scene (default: :func:`perception.scenes.second_scene`).

    Returns:
        ``{"seen": n cells with terrain evidence, "right": share right, "per_terrain": ...}``.
    """
    from perception.scenes import second_scene
    from rabrl_jax.experiments.pipeline.scene import true_terrain

    scene = second_scene() if scene is None else scene
    terr = [i for i, c in enumerate(channels) if c in CLASS_NAMES]
    truth, _ = true_terrain(scene, phi.shape[:2], resolution / scene.grid.resolution)
    if not terr:
        return {"seen": 0, "right": float("nan"), "per_terrain": {}}
    mass = phi[..., terr]
    seen = mass.sum(-1) > 0
    guess = np.asarray([CLASS_NAMES.index(channels[i]) for i in terr])[mass.argmax(-1)]
    ok = (guess == truth) & seen
    per = {
        CLASS_NAMES[c]: float(ok[seen & (truth == c)].mean())
        if (seen & (truth == c)).any()
        else None
        for c in np.unique(truth[seen])
    }
    return {
        "seen": int(seen.sum()),
        "right": float(ok.sum() / max(seen.sum(), 1)),
        "per_terrain": per,
    }


def main(argv: list[str] | None = None) -> int:
    """Write the second drive, run the bag pipeline on it, print the terrain accuracy."""
    from rabrl_jax.experiments.pipeline.bag import run_bag
    from rabrl_jax.experiments.pipeline.config import bag_config, default_config
    from rabrl_jax.experiments.pipeline.report import print_summary

    p = argparse.ArgumentParser(description="The bag pipeline on the second test drive.")
    p.add_argument("--out", default="results/second_drive")
    p.add_argument("--small", action="store_true")
    p.add_argument("--frames", type=int, default=120)
    p.add_argument("--first", action="store_true", help="the first renderer's drive instead")
    p.add_argument(
        "--slack",
        type=float,
        default=None,
        help="the source's USSL rules with this merge slack (default: the bag's rules)",
    )
    args = p.parse_args(argv)
    scene = None
    if args.first:
        from perception.render import DEFAULT_LOOK
        from perception.scenes import default_camera
        from rabrl_jax.experiments.pipeline.scene import pipeline_drive, pipeline_scene

        scene, p = pipeline_scene(), pipeline_drive(0.25)
        poses = p[np.linspace(0, len(p) - 1, args.frames).round().astype(int)]
        bag, cam, terr = write_drive_bag(
            args.out, scene, default_camera(160, 120), poses, DEFAULT_LOOK, 0.5, [72, 96]
        )
    else:
        bag, cam, terr = write_second_drive(args.out, args.frames)
    cfg = bag_config(args.small) if args.slack is None else default_config(args.small)
    if args.slack is not None:
        from dataclasses import replace

        cfg = replace(cfg, ussl=replace(cfg.ussl, slack=args.slack))
    res = run_bag(
        Path(args.out) / "run", bag, camera_yaml=cam, terrains_yaml=terr, config=cfg,
        verbose=True,
    )  # fmt: skip
    print_summary(res)
    acc = terrain_accuracy(res.phi, res.channels, cfg.map_resolution * cfg.mdp_factor, scene)
    print(f"terrain right on {100 * acc['right']:.1f} % of {acc['seen']} seen cells {acc}")
    return 0


if __name__ == "__main__":
    import sys

    sys.exit(main())
