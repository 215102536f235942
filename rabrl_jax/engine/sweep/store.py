"""A resumable, atomic chunk store for long sweeps (used by :func:`rabrl_jax.sweep`).

A store is a directory::

    manifest.json      what the chunks were computed from (and its hash)
    chunk-3fd3333333333333-000000000-5be0c2a1f3d49e77.npz
    ...                one finished chunk: its first row's beta and weight vector, and a
                       digest of all its rows
    forward.token, claim-3fd3333333333333-000000064-...
                       only while sweeps that share the store run (below)

Every file is written to a temporary name in the same directory, flushed to disk and then
renamed over its final name (``os.replace``, atomic on POSIX and Windows), so a sweep that is
killed at any moment leaves only complete chunks (and perhaps a stray ``.tmp`` file, which is
ignored and removed later). A store whose manifest hash differs from the current inputs is
refused with the names of the inputs that differ, so results of different problems are never
mixed.

Sweeps that share a store without dividing the chunks between them (no ``processes``; e.g.
the same command started twice, or three times) take the chunks from both ends: the first to
create ``forward.token`` takes them in order, the others in reverse. Each skips the chunks the
others have saved meanwhile, and claims a chunk before solving it (``claim-<...>`` for
``chunk-<...>.npz``, created exclusively, removed once the chunk is saved), so that no two of
them solve the same chunk: a sweep leaves a chunk another one has claimed for the end, and then
waits for it.
A token or claim whose process is gone (on this host) is taken over; one from another host,
where that cannot be known, is taken over once it is older than the sweep's stale age. A stale
forward token only makes a later sweep take the chunks in reverse, which gives the same result.

Each chunk records, for every row, its ``beta`` and the index of its weight vector in the
reward space, so a sweep resumed with another chunk size (another memory budget or device
count), or with other betas (more betas, a finer grid), reuses every finished row. The betas
are therefore not part of the hash, but the step cost is (and by default it follows the
largest beta).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import re
import socket
import time
import uuid
import warnings

import numpy as np

FORMAT = "rabrl-sweep-store"
VERSION = 2
MANIFEST = "manifest.json"
STALE_SECONDS = 600.0
"""Age after which a temporary file in a store is taken as left by a killed writer."""
FORWARD_TOKEN = "forward.token"
"""Held by the sweep that takes a shared store's chunks in order (module docstring)."""


def claim_name(name: str) -> str:
    """The file name of the chunk ``name``'s claim: ``claim-<...>`` for ``chunk-<...>.npz``
    (module docstring)."""
    return "claim-" + name[len("chunk-") : -len(".npz")]


_CHUNK_RE = re.compile(r"^chunk-[0-9a-f]{16}-\d{9,}-[0-9a-f]{16}\.npz$")


def digest(*parts) -> str:
    """SHA-256 hex digest of arrays, numbers and strings (exact bytes of arrays, with dtypes
    and shapes, so that ``1.0`` and ``1.0 + 1e-16`` differ)."""
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray | np.generic):
            a = np.ascontiguousarray(p)
            h.update(f"array:{a.dtype.str}:{a.shape}:".encode())
            h.update(a.tobytes())
        elif isinstance(p, bytes):
            h.update(b"bytes:" + p)
        else:
            h.update(f"{type(p).__name__}:{p!r};".encode())
    return h.hexdigest()


def _fsync_dir(path: str) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def atomic_write(path: str, write) -> None:
    """Write a file atomically: ``write(fileobj)`` into a temporary file next to ``path``,
    ``fsync`` it, then ``os.replace`` it onto ``path``. The temporary file is removed on any
    error (including ``KeyboardInterrupt``)."""
    directory, name = os.path.split(os.path.abspath(path))
    tmp = os.path.join(directory, f".{name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.remove(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_dir(directory)


def check_folder(path) -> None:
    """Check that ``path`` can hold a store: missing, empty (but for temporary files), or a
    store (it has a manifest), so that a command can refuse a wrong folder before any work.

    Raises:
      ValueError: when ``path`` is a file, or a non-empty directory with no manifest.
    """
    path = os.fspath(path)
    if os.path.exists(path) and not os.path.isdir(path):
        raise ValueError(f"sweep store {path!r} is a file, not a directory")
    if not os.path.isdir(path) or os.path.exists(os.path.join(path, MANIFEST)):
        return
    names = os.listdir(path)
    if MANIFEST in names:  # another sweep made the store since the test above
        return
    stray = sorted(n for n in names if not n.endswith(".tmp"))
    if stray:
        raise ValueError(
            f"sweep store {path!r} is not empty and has no {MANIFEST} "
            f"(found {stray[0]!r}): use an empty or new directory"
        )


class StoreMismatch(ValueError):
    """A store made with other inputs.

    Attributes:
      different: names of the inputs that differ.
      info: the ``info`` recorded in the store's manifest.
    """

    def __init__(self, message: str, different: list[str], info: dict):
        super().__init__(message)
        self.different = different
        self.info = info


@dataclasses.dataclass(frozen=True)
class Chunk:
    """Finished rows of a solve (``n`` rows).

    Attributes:
      betas: ``[n]`` float64 beta of each row.
      vectors: ``[n]`` int64 index of each row's weight vector in the reward space.
      log_likelihood: ``[n, M]`` float64 per-demonstration log-likelihoods.
      converged: ``[n, G]`` bool.
      iters: ``[n, G]`` int64 value-iteration sweeps.
    """

    betas: np.ndarray
    vectors: np.ndarray
    log_likelihood: np.ndarray
    converged: np.ndarray
    iters: np.ndarray


def beta_bits(betas) -> np.ndarray:
    """The exact float64 bits of betas as ``uint64`` (``-0.0`` taken as ``0.0``)."""
    return (np.asarray(betas, np.float64) + 0.0).view(np.uint64)


class ChunkStore:
    """A directory of finished chunks for one set of inputs.

    Args:
      path: the directory (created if missing).
      key: ``{input name: hex digest}`` of everything the chunks depend on.
      info: JSON-serialisable description recorded in the manifest (not compared).

    Raises:
      StoreMismatch: when ``path`` holds a store made with other inputs (naming the inputs
        that differ).
      ValueError: when ``path`` is a non-empty directory that is not a store, or a file.
    """

    def __init__(self, path, key: dict[str, str], info: dict | None = None):
        self.path = os.fspath(path)
        self.owner = _owner()
        self.key = dict(sorted(key.items()))
        self.hash = digest(json.dumps(self.key, sort_keys=True))
        check_folder(self.path)
        os.makedirs(self.path, exist_ok=True)
        manifest = os.path.join(self.path, MANIFEST)
        if os.path.exists(manifest):
            self._check(manifest)
        else:  # a new store (another process may be creating the same one: same content)
            body = {"format": FORMAT, "version": VERSION, "hash": self.hash, "inputs": self.key}
            body["info"] = info or {}
            data = json.dumps(body, indent=2, sort_keys=True).encode()
            atomic_write(manifest, lambda f: f.write(data))
        self._clean_tmp()

    def _check(self, manifest: str) -> None:
        try:
            with open(manifest) as f:
                body = json.load(f)
        except (OSError, json.JSONDecodeError) as e:
            raise ValueError(f"sweep store {self.path!r}: unreadable {MANIFEST} ({e})") from e
        if body.get("format") != FORMAT:
            raise ValueError(f"{self.path!r} is not a rabrl sweep store (bad {MANIFEST})")
        if body.get("version") != VERSION:
            raise ValueError(
                f"sweep store {self.path!r} has format version {body.get('version')}, this "
                f"rabrl_jax writes version {VERSION}: use a new directory"
            )
        if body.get("hash") != self.hash:
            old = body.get("inputs", {})
            diff = sorted(k for k in set(old) | set(self.key) if old.get(k) != self.key.get(k))
            raise StoreMismatch(
                f"sweep store {self.path!r} was made with other inputs (different: "
                f"{', '.join(diff) or 'unknown'}; store hash {str(body.get('hash'))[:12]}, "
                f"these inputs {self.hash[:12]}): use another store directory, or delete this "
                f"one to start over",
                diff,
                body.get("info", {}) if isinstance(body.get("info"), dict) else {},
            )

    def _clean_tmp(self, min_age: float = STALE_SECONDS) -> None:
        """Remove temporary files left by killed writers (older than ``min_age`` seconds, so
        that the files other processes are writing right now are left alone)."""
        now = time.time()
        for name in os.listdir(self.path):
            if name.endswith(".tmp"):
                path = os.path.join(self.path, name)
                try:
                    if now - os.path.getmtime(path) > min_age:
                        os.remove(path)
                except OSError:  # already gone
                    pass

    @staticmethod
    def chunk_name(chunk: Chunk) -> str:
        """``chunk-<first row's beta bits>-<first row's vector>-<digest of all rows>.npz``: the
        same rows always get the same name, other rows another one."""
        b = beta_bits(chunk.betas)
        v = np.asarray(chunk.vectors, np.int64)
        rows = digest(b, v)[:16]
        return f"chunk-{int(b[0]):016x}-{int(v[0]):09d}-{rows}.npz"

    def take_forward(self) -> bool:
        """Whether this sweep takes the chunks in order: it created the store's
        :data:`FORWARD_TOKEN` (or took over one left by a process of this host that is gone).
        ``False``: another sweep holds it, and this one takes the chunks in reverse."""
        return _take(os.path.join(self.path, FORWARD_TOKEN), self.owner)

    def release_forward(self) -> None:
        """Remove :data:`FORWARD_TOKEN` if this sweep holds it, or a process of this host
        that is gone does (a sweep killed while it held it: no debris is left)."""
        _release(os.path.join(self.path, FORWARD_TOKEN), self.owner, or_gone=True)

    def claim(self, name: str, stale_after: float = STALE_SECONDS) -> bool:
        """Claim the chunk ``name`` (:meth:`chunk_name`) before solving it: ``True`` when this
        process now holds its claim, ``False`` while another live process does. A claim of a
        process of this host that is gone, or one from another host older than
        ``stale_after`` seconds, is taken over."""
        return _take(os.path.join(self.path, claim_name(name)), self.owner, stale_after)

    def release(self, name: str) -> None:
        """Remove this process's claim of the chunk ``name`` (after saving it, or on failure)."""
        _release(os.path.join(self.path, claim_name(name)), self.owner)

    def saved(self, name: str) -> bool:
        """Whether the chunk ``name`` is on disk (finished)."""
        return os.path.exists(os.path.join(self.path, name))

    def names(self) -> list[str]:
        """File names of every finished chunk on disk, sorted."""
        return sorted(n for n in os.listdir(self.path) if _CHUNK_RE.match(n))

    def save(self, chunk: Chunk) -> str:
        """Write one finished chunk atomically; returns its file name."""
        n = len(chunk.betas)
        if n < 1 or chunk.vectors.shape != (n,) or chunk.log_likelihood.shape[0] != n:
            raise ValueError("a chunk needs n >= 1 rows with a beta and a vector index each")
        name = self.chunk_name(chunk)

        def write(f):
            np.savez(
                f,
                betas=np.asarray(chunk.betas, np.float64),
                vectors=np.asarray(chunk.vectors, np.int64),
                log_likelihood=np.asarray(chunk.log_likelihood, np.float64),
                converged=np.asarray(chunk.converged, bool),
                iters=np.asarray(chunk.iters, np.int64),
            )

        atomic_write(os.path.join(self.path, name), write)
        return name

    def load(self, name: str, num_demos: int, num_goals: int) -> Chunk | None:
        """Read a finished chunk; ``None`` (with a warning) if it is unreadable or malformed,
        so that its rows are recomputed."""
        path = os.path.join(self.path, name)
        try:
            with np.load(path, allow_pickle=False) as z:
                parts = [z[k] for k in ("betas", "vectors", "log_likelihood", "converged", "iters")]
        except Exception as e:  # noqa: BLE001 - any damage means: recompute it
            warnings.warn(f"sweep store: ignoring unreadable {path} ({e})", stacklevel=2)
            return None
        betas, vectors, ll, conv, it = parts
        n = betas.shape[0] if betas.ndim == 1 else -1
        if (
            vectors.shape != (n,)
            or ll.shape != (n, num_demos)
            or conv.shape != (n, num_goals)
            or it.shape != conv.shape
        ):
            warnings.warn(f"sweep store: ignoring malformed {path}", stacklevel=2)
            return None
        return Chunk(betas, vectors.astype(np.int64), ll, conv.astype(bool), it)


def _owner() -> str:
    """``"host pid id"``: what :data:`FORWARD_TOKEN` and a claim hold (the ``id`` tells apart
    two sweeps of one process, e.g. in two threads)."""
    return f"{socket.gethostname()} {os.getpid()} {uuid.uuid4().hex[:12]}"


def _take(path: str, owner: str, stale_after: float | None = None) -> bool:
    """Create the token ``path`` exclusively with ``owner`` in it: ``True`` when ``owner``
    now holds it (made, or taken over from a process that is gone, see :func:`_gone`),
    ``False`` while another holds it."""
    for _ in range(2):
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            if not _gone(path, stale_after):
                return False
            try:
                os.remove(path)
            except FileNotFoundError:
                pass
            continue
        with os.fdopen(fd, "w") as f:
            f.write(owner)
        return True
    return False


def _release(path: str, owner: str, *, or_gone: bool = False) -> None:
    """Remove the token ``path`` if ``owner`` holds it (or, with ``or_gone``, a process known
    to be gone does, :func:`_gone`)."""
    try:
        if _holder(path) == owner or (or_gone and os.path.exists(path) and _gone(path)):
            os.remove(path)
    except OSError:
        pass


def _holder(path: str) -> str | None:
    """What the token ``path`` holds, ``None`` if it cannot be read."""
    try:
        with open(path) as f:
            return f.read().strip()
    except OSError:
        return None


def _gone(token: str, stale_after: float | None = None) -> bool:
    """Whether the process that wrote ``token`` (``"host pid [id]"``) is known to be gone: a
    process of this host that no longer runs, a token of another host older than
    ``stale_after`` seconds (never, without it), or a token that has not been readable as one
    for a minute (one just created is being written)."""
    try:
        with open(token) as f:
            host, pid = f.read().split()[:2]
        pid = int(pid)
    except FileNotFoundError:
        return True
    except (OSError, ValueError):
        return _older(token, 60.0)
    if host != socket.gethostname():
        return stale_after is not None and _older(token, stale_after)
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def _older(path: str, seconds: float) -> bool:
    """Whether ``path`` was last written more than ``seconds`` ago (or is gone)."""
    try:
        return time.time() - os.path.getmtime(path) > seconds
    except OSError:
        return True
