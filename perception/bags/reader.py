"""Streaming ROS bags: topic choice, poses from topics or TF, frames one at a time (§9.6).

:func:`open_bag` reads a bag's topics, its poses (small) and its camera intrinsics, and
returns a :class:`BagSource` whose :meth:`BagSource.frames` decodes the images one at a
time (never the whole bag in memory). Times are seconds from the bag's start time (the
receive time of its first message, any topic).

Choices, when not given:

* image topic: the only ``Image`` / ``CompressedImage`` topic;
* ``CameraInfo`` topic: the one in the image topic's namespace (``/cam/color/image_raw``
  -> ``/cam/color/camera_info``), else the only one;
* poses: the only ``PoseStamped`` / ``PoseWithCovarianceStamped`` / ``Odometry`` topic; with
  none, the TF tree (``/tf`` + ``/tf_static``) from ``map`` (or ``odom`` when the tree has no
  ``map``) to ``base_link``.

Damaged recordings (a killed ``rosbag record``'s ``.bag.active``, a truncated ``.bag`` or
``.mcap``) raise :class:`DamagedBagError` naming the repair (``rosbag reindex``, ``mcap
recover``); ``salvage=True`` reads the readable part instead (:mod:`perception.bags.salvage`).
"""

from __future__ import annotations

import posixpath
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from perception.bags.camera_info import camera_from_info
from perception.bags.encodings import GREY_ENCODINGS, IMAGE_TYPES, image_from_msg
from perception.bags.poses import POSE_TYPES, PoseTrack, norm_type, pose_from_msg, stamp_ns
from perception.bags.tf import TF_TYPES, TFTree

__all__ = [
    "CAMERA_INFO_TYPES",
    "BagSource",
    "DamagedBagError",
    "Frame",
    "FrameCounts",
    "camera_info_for",
    "open_bag",
]

CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)
_NS = 1_000_000_000


class DamagedBagError(ValueError):
    """A bag that cannot be read as it is; the message names the repair."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One image of the bag with the robot pose at its time.

    Attributes:
        image: ``[h, w, 3]`` uint8 RGB.
        pose: ``[3]`` robot pose ``(x, y, yaw)``.
        stamp: Header stamp (ns; the receive time when the header has none).
        time: Seconds from the bag's start time.
    """

    image: np.ndarray
    pose: np.ndarray
    stamp: int
    time: float


@dataclass
class FrameCounts:
    """Running tally of :meth:`BagSource.frames` (filled in as the frames come).

    Attributes:
        in_window: Image messages inside ``[start, end]``.
        skipped: Of those, left out by ``every``.
        no_pose: Left out for want of a pose within the pose source's gap.
        kept: Frames yielded.
    """

    in_window: int = 0
    skipped: int = 0
    no_pose: int = 0
    kept: int = 0


def _topics(conns, types) -> list[str]:
    return sorted({c.topic for c in conns if norm_type(c.msgtype) in types})


def _choose(conns, types, topic: str | None, what: str, flag: str) -> str | None:
    have = _topics(conns, types)
    if topic is not None:
        if topic not in have:
            raise ValueError(f"no {what} topic {topic!r} in the bag (found {have})")
        return topic
    if len(have) > 1:
        raise ValueError(f"the bag has several {what} topics {have}: choose one with {flag}")
    return have[0] if have else None


def camera_info_for(image_topic: str | None, info_topics: list[str]) -> str | None:
    """The ``CameraInfo`` topic of an image topic's camera: the one in the same namespace.

    ``/cam/color/image_raw`` and ``/cam/color/image_raw/compressed`` belong to
    ``/cam/color/camera_info``. Without a namespace match, the one whose namespace shares
    the longest prefix with the image's, when that is unique; None when nothing decides.
    """
    if not info_topics:
        return None
    if len(info_topics) == 1:
        return info_topics[0]
    if image_topic is None:
        return None
    t = image_topic.rstrip("/")
    for suffix in ("/compressed", "/compressedDepth", "/theora"):
        if t.endswith(suffix):
            t = t[: -len(suffix)]
    ns = posixpath.dirname(t)
    same = [i for i in info_topics if posixpath.dirname(i.rstrip("/")) == ns]
    if len(same) == 1:
        return same[0]

    def common(i: str) -> int:
        a, b = ns.split("/"), posixpath.dirname(i).split("/")
        n = 0
        while n < min(len(a), len(b)) and a[n] == b[n]:
            n += 1
        return n

    scores = [common(i) for i in info_topics]
    best = max(scores)
    return info_topics[scores.index(best)] if scores.count(best) == 1 and best > 1 else None


def _ros1_by_content(path: Path, store):
    """An AnyReader of a ROS1 bag whose name does not end in ``.bag`` (rosbags picks the
    format by the suffix): read through a ``.bag`` link in a temporary folder, removed on
    ``close``."""
    import shutil
    import tempfile

    from rosbags.highlevel import AnyReader

    tmp = Path(tempfile.mkdtemp(prefix="rabrl_bag_"))
    link = tmp / (path.name.split(".")[0] + ".bag")
    link.symlink_to(path.resolve())

    class Reader(AnyReader):
        def close(self) -> None:
            try:
                super().close()
            finally:
                shutil.rmtree(tmp, ignore_errors=True)

    try:
        return Reader([link], default_typestore=store)
    except Exception:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _open_reader(path: Path, salvage: bool):
    """An open AnyReader (or a salvage reader), or DamagedBagError naming the repair."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from perception.bags import salvage as salv

    store = get_typestore(Stores.ROS2_HUMBLE)
    damaged = salv.damage_kind(path)
    if damaged is None:
        try:
            if path.is_file() and path.suffix != ".bag" and salv.ros1_index_pos(path):
                reader = _ros1_by_content(path, store)  # e.g. a reindexed ``.bag.active``
            else:
                reader = AnyReader([path], default_typestore=store)
            reader.open()
            return reader
        except Exception as e:  # rosbags raises its own errors, and struct/OS errors
            damaged = salv.damage_kind(path, str(e)) or "unreadable"
            detail = f"{type(e).__name__}: {e}"
    else:
        detail = damaged
    if salvage:
        return salv.SalvageReader(path)
    raise DamagedBagError(salv.repair_message(path, damaged, detail))


def _read_tf(reader, conns, t0: int, max_gap: float) -> TFTree:
    records = []
    for conn, t, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        static = "static" in conn.topic
        for tr in msg.transforms:
            q, p = tr.transform.rotation, tr.transform.translation
            ts = (stamp_ns(tr, t) - t0) / _NS
            records.append(
                (ts, tr.header.frame_id, tr.child_frame_id, (p.x, p.y, p.z), (q.x, q.y, q.z, q.w))
                + (static,)
            )
    return TFTree.from_transforms(records, max_gap)


def _tf_frames(tf_arg: str | None, tree: TFTree) -> tuple[str, str]:
    if tf_arg:
        parts = str(tf_arg).split(":")
        if len(parts) != 2 or not all(parts):
            raise ValueError(f"--tf must be WORLD:ROBOT (e.g. map:base_link), got {tf_arg!r}")
        return parts[0], parts[1]
    return ("map" if "map" in tree.frames else "odom"), "base_link"


@dataclass(frozen=True, eq=False)
class BagSource:
    """An opened bag: what will be read, and :meth:`frames` to stream it.

    Attributes:
        path: The bag.
        image_topic: The image topic read; ``image_type`` its message type and
            ``image_count`` its messages.
        camera_info_topic: The ``CameraInfo`` topic used (or None).
        camera: Intrinsics from it (with the mount given to :func:`open_bag`), or None.
        pose_source: What the poses come from, in words (a topic, or a TF chain).
        poses: The pose track: ``poses.at(times_s) -> (poses [N, 3], ok [N])``.
        start_ns: The bag's start time; ``duration`` in seconds.
        pose_span: First and last time (s from the start) with a pose.
        encoding: The first image's encoding (``"compressed"`` for compressed images).
        salvaged: Read from a damaged recording's readable part.
        topics: Every topic and its message type.
    """

    path: Path
    image_topic: str
    image_type: str
    image_count: int
    camera_info_topic: str | None
    camera: Any
    pose_source: str
    poses: Any
    start_ns: int
    duration: float
    pose_span: tuple[float, float]
    encoding: str
    salvaged: bool
    topics: dict[str, str]

    @property
    def grey(self) -> bool:
        """The images are single-channel (``mono8`` and the like)."""
        return self.encoding.lower() in GREY_ENCODINGS

    def frames(
        self,
        every: int = 1,
        max_frames: int | None = None,
        start: float | None = None,
        end: float | None = None,
        counts: FrameCounts | None = None,
    ) -> Iterator[Frame]:
        """Stream the frames that have a pose, one decoded image at a time.

        Args:
            every: Keep every ``every``-th image message inside ``[start, end]``.
            max_frames: Stop after this many frames.
            start: First time (s from the bag's start) to read.
            end: Last time (s from the bag's start) to read.
            counts: Optional :class:`FrameCounts` to fill in.

        Yields:
            :class:`Frame` s in bag order.
        """
        c = FrameCounts() if counts is None else counts
        kw = {}
        if start is not None:
            kw["start"] = self.start_ns + int((start - 1.0) * _NS)
        if end is not None:
            kw["stop"] = self.start_ns + int((end + 1.0) * _NS)
        shape = None
        reader = _open_reader(self.path, self.salvaged)
        try:
            conns = [x for x in reader.connections if x.topic == self.image_topic]
            for conn, t, raw in reader.messages(connections=conns, **kw):
                msg = reader.deserialize(raw, conn.msgtype)
                ns = stamp_ns(msg, t)
                ts = (ns - self.start_ns) / _NS
                if (start is not None and ts < start) or (end is not None and ts > end):
                    continue
                c.in_window += 1
                if (c.in_window - 1) % int(every):
                    c.skipped += 1
                    continue
                pose, ok = self.poses.at([ts])
                if not ok[0]:
                    c.no_pose += 1
                    continue
                image = image_from_msg(msg, conn.msgtype)
                if shape is None:
                    shape = image.shape
                elif image.shape != shape:
                    raise ValueError(
                        f"{self.path}: images of different sizes {shape}, {image.shape}"
                    )
                c.kept += 1
                yield Frame(image, pose[0], int(ns), float(ts))
                if max_frames is not None and c.kept >= int(max_frames):
                    return
        finally:
            reader.close()


def _first(reader, conns):
    for conn, t, raw in reader.messages(connections=conns):
        return conn, t, reader.deserialize(raw, conn.msgtype)
    return None


def open_bag(
    path: str | Path,
    image_topic: str | None = None,
    pose_topic: str | None = None,
    camera_info_topic: str | None = None,
    tf: str | None = None,
    max_gap: float = 0.2,
    salvage: bool = False,
    **mount: float,
) -> BagSource:
    """Open a ROS1 ``.bag``, a ROS2 bag folder, a bare ``.mcap`` or ``.db3`` (§9.6).

    Args:
        path: The bag.
        image_topic: Image topic (default: the only one).
        pose_topic: Pose topic (default: the only one; with none, the TF tree).
        camera_info_topic: ``CameraInfo`` topic (default: the image's namespace).
        tf: ``"WORLD:ROBOT"`` frames of the TF chain to use for the poses (default, when
            there is no pose topic: ``map`` or else ``odom``, and ``base_link``).
        max_gap: Largest time (s) between a frame and the nearest pose sample.
        salvage: Read the readable part of a damaged recording instead of refusing it.
        **mount: Camera mounting for the ``CameraInfo`` camera (see
            :func:`perception.bags.camera_info.camera_from_info`).

    Raises:
        FileNotFoundError: When the bag does not exist.
        DamagedBagError: On a damaged recording (without ``salvage``).
        ValueError: On missing or ambiguous topics, or no pose source.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"bag not found: {p}")
    if not max_gap >= 0:
        raise ValueError(f"max_gap must be >= 0, got {max_gap}")
    reader = _open_reader(p, salvage)
    try:
        conns = reader.connections
        topics = {c.topic: norm_type(c.msgtype) for c in conns}
        img, info = _camera_topics(p, conns, topics, image_topic, camera_info_topic)
        t0 = int(reader.start_time)
        duration = (int(reader.end_time) - t0) / _NS
        track, source = _pose_source(p, reader, conns, topics, pose_topic, tf, t0, max_gap)
        camera = None
        if info is not None:
            first = _first(reader, [c for c in conns if c.topic == info])
            if first is not None:
                camera = camera_from_info(first[2], **mount)
        first = _first(reader, [c for c in conns if c.topic == img])
        if first is None:
            raise ValueError(f"{p}: no image messages on {img}")
        enc = getattr(first[2], "encoding", "compressed")
        count = sum(int(c.msgcount) for c in conns if c.topic == img)
    finally:
        reader.close()
    return BagSource(
        path=p,
        image_topic=img,
        image_type=topics[img],
        image_count=count,
        camera_info_topic=info,
        camera=camera,
        pose_source=source,
        poses=track,
        start_ns=t0,
        duration=duration,
        pose_span=track.span,
        encoding=str(enc),
        salvaged=isinstance(reader, _salvage_type()),
        topics=topics,
    )


def _camera_topics(p, conns, topics, image_topic, camera_info_topic):
    """The image topic and its ``CameraInfo`` topic (or None)."""
    img = _choose(conns, IMAGE_TYPES, image_topic, "image", "--image-topic")
    if img is None:
        raise ValueError(f"{p}: no sensor_msgs/Image or CompressedImage topic (topics: {topics})")
    infos = _topics(conns, CAMERA_INFO_TYPES)
    if camera_info_topic is not None:
        return img, _choose(conns, CAMERA_INFO_TYPES, camera_info_topic, "camera info", "")
    info = camera_info_for(img, infos)
    if info is None and infos:
        raise ValueError(
            f"the bag has several camera info topics {infos} and none is in the namespace of "
            f"{img}: choose one with --camera-info-topic"
        )
    return img, info


def _pose_source(p, reader, conns, topics, pose_topic, tf, t0: int, max_gap: float):
    """The pose track (a pose topic, else the TF tree) and its description."""
    pose_t = None
    if tf is not None:
        _tf_frames(tf, None)  # a malformed --tf is named before the bag is read
    if tf is None:
        pose_t = _choose(
            conns, POSE_TYPES, pose_topic, "pose", "--pose-topic (or --tf WORLD:ROBOT)"
        )
    if pose_t is not None:
        times, poses = [], []
        for conn, t, raw in reader.messages(connections=[c for c in conns if c.topic == pose_t]):
            msg = reader.deserialize(raw, conn.msgtype)
            times.append((stamp_ns(msg, t) - t0) / _NS)
            poses.append(pose_from_msg(msg, conn.msgtype))
        if not times:
            raise ValueError(f"{p}: the pose topic {pose_t} has no messages")
        return PoseTrack.from_samples(times, poses, max_gap), f"topic {pose_t} ({topics[pose_t]})"
    tf_conns = [c for c in conns if norm_type(c.msgtype) in TF_TYPES]
    if not tf_conns and tf is not None:
        pose_topics = _topics(conns, POSE_TYPES)
        hint = f" (its pose topics: {', '.join(pose_topics)}: drop --tf to use one)"
        raise ValueError(f"{p}: --tf {tf}: the bag has no /tf{hint if pose_topics else ''}")
    if not tf_conns:
        raise ValueError(
            f"{p}: no pose: no geometry_msgs/PoseStamped, PoseWithCovarianceStamped or "
            "nav_msgs/Odometry topic, and no /tf"
        )
    tree = _read_tf(reader, tf_conns, t0, max_gap)
    world, robot = _tf_frames(tf, tree)
    return _TFTrack(tree, world, robot), f"TF {' -> '.join(tree.chain(world, robot))}"


def _salvage_type():
    from perception.bags.salvage import SalvageReader

    return SalvageReader


@dataclass(frozen=True, eq=False)
class _TFTrack:
    tree: TFTree
    world: str
    robot: str

    def at(self, times):
        return self.tree.planar(self.world, self.robot, times)

    @property
    def span(self) -> tuple[float, float]:
        chain = self.tree.chain(self.world, self.robot)[1:]
        ts = [self.tree.edges[c].times for c in chain if not self.tree.edges[c].static]
        if not ts:
            return (-np.inf, np.inf)
        return (max(float(t[0]) for t in ts), min(float(t[-1]) for t in ts))
