"""Damaged recordings: what is wrong, the repair to name, and reading the readable part.

A ``rosbag record`` that was killed leaves a ``.bag.active`` file without its index; a
truncated ``.bag`` has a header pointing at an index past the end; a truncated ``.mcap``
has no footer. ``rosbag reindex`` and ``mcap recover`` repair them. Without those tools,
:class:`SalvageReader` reads the records one after the other from the start of the file
(ROS1: connection and message records, inside chunks compressed with bz2 or lz4 or not;
MCAP: schema, channel and message records, inside chunks compressed with zstd or lz4 or
not) up to the first record that is cut off, and offers the same interface as
``rosbags.highlevel.AnyReader`` for the pipeline's use.
"""

from __future__ import annotations

import bz2
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from perception.bags.poses import norm_type

__all__ = ["SalvageReader", "damage_kind", "repair_message", "ros1_index_pos"]

_ROS1_MAGIC = b"#ROSBAG V2.0\n"
_MCAP_MAGIC = b"\x89MCAP0\r\n"


def _bag_file(path: Path) -> Path:
    if path.is_dir():
        files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
        return files[0] if files else path
    return path


def _format(path: Path) -> str:
    f = _bag_file(path)
    if not f.is_file():
        return "unknown"
    with open(f, "rb") as fh:
        head = fh.read(16)
    if head.startswith(_ROS1_MAGIC):
        return "ros1"
    if head.startswith(_MCAP_MAGIC):
        return "mcap"
    if head.startswith(b"SQLite format 3"):
        return "sqlite"
    return "unknown"


def ros1_index_pos(path: Path) -> int | None:
    """The ``index_pos`` of a ROS1 bag's header record (0 while ``rosbag record`` is still
    writing, or after it was killed), or None when the file is not a ROS1 bag."""
    f = _bag_file(path)
    if not f.is_file():
        return None
    with open(f, "rb") as fh:
        head = fh.read(4096)
    if not head.startswith(_ROS1_MAGIC) or len(head) < len(_ROS1_MAGIC) + 4:
        return None
    (hl,) = struct.unpack_from("<I", head, len(_ROS1_MAGIC))
    hdr = head[len(_ROS1_MAGIC) + 4 : len(_ROS1_MAGIC) + 4 + hl]
    pos = _fields(hdr).get("index_pos")
    return struct.unpack("<Q", pos)[0] if pos is not None and len(pos) == 8 else 0


def damage_kind(path: Path, error: str | None = None) -> str | None:
    """What is wrong with a bag, judged by its content (not its name).

    Returns:
        ``"active"`` for a ROS1 recording that was never closed (header ``index_pos`` 0: no
        index), ``"ros1"`` for a ROS1 index past the end of the file; otherwise, after a
        reader's ``error``, the file's format (``"ros1"``, ``"mcap"``, ``"sqlite"``, or
        ``"active"`` for an unreadable ``.active`` file); None when nothing looks wrong
        (yet). A ``.bag.active`` repaired in place by ``rosbag reindex`` has an index and
        is read as it is.
    """
    pos = ros1_index_pos(path)
    if pos is not None:
        size = _bag_file(path).stat().st_size
        if pos == 0:
            return "active"
        if pos >= size:
            return "ros1"
    if error is None:
        return None
    if path.name.endswith(".active") and pos is None:
        return "active"
    return _format(path)


def repair_message(path: Path, kind: str, detail: str) -> str:
    """One line: what is wrong with the bag, the tool that repairs it, and ``--salvage``."""
    try:
        n = sum(c.msgcount for c in SalvageReader(path).connections)
        offer = f"or rerun with --salvage to read its readable part ({n} messages)"
    except Exception:  # nothing readable
        n, offer = 0, "nothing in it is readable as it is"
    f = _bag_file(path)
    if kind == "active" or (kind == "ros1" and _format(path) == "ros1"):
        what = (
            "is a recording that was not closed (rosbag record was killed)"
            if kind == "active"
            else f"has a damaged or missing index ({detail})"
        )
        return (
            f"{path} {what}: repair it with `rosbag reindex {f}` (it rewrites the file in "
            f"place and keeps the original as {_reindex_backup(f)}), {offer}"
        )
    if kind == "mcap":
        return (
            f"{path} is a truncated or damaged MCAP file ({detail}): repair it with "
            f"`mcap recover {f} -o recovered.mcap`, {offer}"
        )
    if kind == "sqlite":
        return (
            f"{path}: the sqlite3 bag cannot be read ({detail}); {offer}"
            if n
            else (f"{path}: the sqlite3 bag cannot be read ({detail})")
        )
    return f"{path}: cannot read the bag ({detail})"


def _reindex_backup(f: Path) -> str:
    """The copy ``rosbag reindex`` keeps of the file it rewrites: ``X.orig.EXT``."""
    return str(f.with_name(f"{f.stem}.orig{f.suffix}"))


@dataclass
class _Conn:
    id: int
    topic: str
    msgtype: str
    msgdef: str
    encoding: str  # "ros1", "cdr"
    msgcount: int = 0


def _fields(buf: bytes) -> dict[str, bytes]:
    out, i = {}, 0
    while i + 4 <= len(buf):
        (n,) = struct.unpack_from("<I", buf, i)
        item = buf[i + 4 : i + 4 + n]
        i += 4 + n
        k, _, v = item.partition(b"=")
        out[k.decode("latin-1")] = v
    return out


def _ros1_records(data: bytes) -> Iterator[tuple[int, dict, bytes]]:
    i = 0
    while i + 4 <= len(data):
        (hl,) = struct.unpack_from("<I", data, i)
        if i + 8 + hl > len(data):
            return
        hdr = _fields(data[i + 4 : i + 4 + hl])
        (dl,) = struct.unpack_from("<I", data, i + 4 + hl)
        start = i + 8 + hl
        if "op" not in hdr:
            return
        if start + dl > len(data):  # cut off: an uncompressed chunk is still readable in part
            if hdr["op"][0] == 0x05 and hdr.get("compression", b"none") == b"none":
                yield 0x05, hdr, data[start:]
            return
        yield hdr["op"][0], hdr, data[start : start + dl]
        i = start + dl


def _ros1_walk(path: Path) -> Iterator[tuple[str, object]]:
    data = path.read_bytes()
    if not data.startswith(_ROS1_MAGIC):
        raise ValueError(f"{path}: not a ROS1 bag")

    def inner(records):
        for op, hdr, body in records:
            if op == 0x07:
                ch = _fields(body)
                (cid,) = struct.unpack("<I", hdr["conn"])
                yield "conn", (cid, hdr["topic"].decode(), ch)
            elif op == 0x02:
                (cid,) = struct.unpack("<I", hdr["conn"])
                sec, nsec = struct.unpack("<II", hdr["time"])
                yield "msg", (cid, sec * 1_000_000_000 + nsec, body)
            elif op == 0x05:
                comp = hdr.get("compression", b"none").decode()
                try:
                    if comp == "bz2":
                        body = bz2.decompress(body)
                    elif comp == "lz4":
                        from lz4.frame import decompress

                        body = decompress(body)
                except Exception:  # a chunk cut off at the end of the file
                    return
                yield from inner(_ros1_records(body))

    try:
        yield from inner(_ros1_records(data[len(_ROS1_MAGIC) :]))
    except struct.error:  # a record header cut off
        return


def _mcap_str(buf: bytes, i: int) -> tuple[str, int]:
    (n,) = struct.unpack_from("<I", buf, i)
    return buf[i + 4 : i + 4 + n].decode(), i + 4 + n


def _mcap_records(data: bytes, i: int) -> Iterator[tuple[int, bytes]]:
    while i + 9 <= len(data):
        op, n = struct.unpack_from("<BQ", data, i)
        if i + 9 + n > len(data):  # cut off: an uncompressed chunk is still readable in part
            if op == 0x06:
                yield op, data[i + 9 :]
            return
        yield op, data[i + 9 : i + 9 + n]
        i += 9 + n


def _zstd():
    """The zstd module rosbags itself uses: ``compression.zstd`` (Python 3.14+) or the
    ``backports.zstd`` package it depends on before that."""
    import importlib

    for name in ("compression.zstd", "backports.zstd"):
        try:
            return importlib.import_module(name)
        except ImportError:
            continue
    raise ImportError("no zstd module (rosbags depends on backports.zstd before Python 3.14)")


def _mcap_walk(path: Path) -> Iterator[tuple[str, object]]:
    data = path.read_bytes()
    if not data.startswith(_MCAP_MAGIC):
        raise ValueError(f"{path}: not an MCAP file")
    schemas: dict[int, tuple[str, str, str]] = {}

    def inner(records):
        for op, body in records:
            if op == 0x03:
                (sid,) = struct.unpack_from("<H", body, 0)
                name, j = _mcap_str(body, 2)
                enc, j = _mcap_str(body, j)
                (n,) = struct.unpack_from("<I", body, j)
                schemas[sid] = (name, enc, body[j + 4 : j + 4 + n].decode())
            elif op == 0x04:
                cid, sid = struct.unpack_from("<HH", body, 0)
                topic, j = _mcap_str(body, 4)
                menc, j = _mcap_str(body, j)
                name, enc, text = schemas.get(sid, ("", "", ""))
                yield "conn", (cid, topic, {"type": name, "def": text, "menc": menc})
            elif op == 0x05:
                cid, _, log_time = struct.unpack_from("<HIQ", body, 0)
                yield "msg", (cid, log_time, body[22:])
            elif op == 0x06:
                j = 28
                comp, j = _mcap_str(body, j)
                (n,) = struct.unpack_from("<Q", body, j)
                raw = body[j + 8 : j + 8 + n]
                if len(raw) < n and comp:
                    return  # a compressed chunk cut off
                try:
                    if comp == "zstd":
                        raw = _zstd().decompress(raw)
                    elif comp == "lz4":
                        from lz4.frame import decompress

                        raw = decompress(raw)
                except Exception:
                    return
                yield from inner(_mcap_records(raw, 0))

    try:
        yield from inner(_mcap_records(data, len(_MCAP_MAGIC)))
    except (struct.error, UnicodeDecodeError):  # a record cut off inside its fields
        return


class SalvageReader:
    """Read the readable records of a damaged ROS1 bag or MCAP file, in file order.

    The subset of ``rosbags.highlevel.AnyReader`` the pipeline uses: ``connections``
    (with ``topic``, ``msgtype``, ``msgcount``), ``messages(connections, start, stop)``,
    ``deserialize(raw, msgtype)``, ``start_time`` / ``end_time`` (ns), ``open`` / ``close``.
    The whole file is scanned once on construction (to count the messages).
    """

    def __init__(self, path: str | Path):
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.path = Path(path)
        self.file = _bag_file(self.path)
        fmt = _format(self.path)
        if fmt not in ("ros1", "mcap"):
            raise ValueError(f"{self.path}: only ROS1 bags and MCAP files can be salvaged")
        self._walk = _ros1_walk if fmt == "ros1" else _mcap_walk
        self.typestore = get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)
        self._cdr = fmt == "mcap"
        conns: dict[int, _Conn] = {}
        times = []
        for kind, item in self._walk(self.file):
            if kind == "conn":
                cid, topic, meta = item
                if cid in conns:
                    continue
                if fmt == "ros1":
                    mt, mdef = meta.get("type", b"").decode(), meta.get("message_definition", b"")
                    mdef = mdef.decode()
                else:
                    mt, mdef = meta["type"], meta["def"]
                mt = norm_type(mt)
                if mdef:
                    try:
                        self.typestore.register(get_types_from_msg(mdef, mt))
                    except Exception:  # a definition rosbags cannot parse: use its own
                        pass
                conns[cid] = _Conn(cid, topic, mt, mdef, "cdr" if self._cdr else "ros1")
            elif item[0] in conns:
                conns[item[0]].msgcount += 1
                times.append(item[1])
        if not times:
            raise ValueError(f"{self.path}: no readable message")
        self._conns = conns
        self.start_time, self.end_time = min(times), max(times) + 1
        self.connections = list(conns.values())

    def open(self) -> None:
        """Nothing to do (the file is read per :meth:`messages` call)."""

    def close(self) -> None:
        """Nothing to do."""

    def messages(self, connections=(), start: int | None = None, stop: int | None = None):
        """``(connection, time_ns, raw)`` of the readable messages, in file order."""
        ids = {c.id for c in connections} if connections else set(self._conns)
        for kind, item in self._walk(self.file):
            if kind != "msg" or item[0] not in ids:
                continue
            cid, t, raw = item
            if (start is not None and t < start) or (stop is not None and t >= stop):
                continue
            yield self._conns[cid], t, raw

    def deserialize(self, raw: bytes, msgtype: str):
        """Decode one message (ROS1 serialisation or CDR)."""
        t = norm_type(msgtype)
        if self._cdr:
            return self.typestore.deserialize_cdr(raw, t)
        return self.typestore.deserialize_ros1(raw, t)
