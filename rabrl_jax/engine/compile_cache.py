"""A persistent cache of compiled XLA programs, shared by every process of a user.

Most of the wall time of a first call is XLA compiling the solver (seconds), not solving it
(milliseconds). With the cache on, a program compiled once is read back from disk by later
processes (a fresh ``rabrl fit``, a second sweep worker, the next test run)::

    import rabrl_jax
    rabrl_jax.enable_compilation_cache()   # before the first computation

The CLI turns it on by default. The folder is ``$RABRL_JAX_CACHE`` when that names a folder,
else ``$XDG_CACHE_HOME/rabrl_jax/xla`` (``~/.cache/rabrl_jax/xla``), one subfolder per
jax/jaxlib version. ``RABRL_JAX_CACHE=off`` (or ``0``, ``false``, ``no``) turns it off.

Entries are written atomically (a temporary file renamed into place), so processes sharing the
folder never read half an entry; each entry carries a SHA-256 of its contents, and an entry
that does not match (damaged, truncated) is removed and counted as a miss: the program is
compiled again, the run goes on. JAX's own cache key covers the program, the jax/jaxlib
versions, the backend and the compile options, so an entry from another version is never
used.

JAX's key is the lowered program, so a process must still trace and lower a solver to find
it; with the cache on, :mod:`rabrl_jax.engine.programs` also keeps the solve programs whole in
the ``programs`` subfolder, read back without tracing.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import tempfile
from pathlib import Path

import jax

ENV = "RABRL_JAX_CACHE"
"""Environment variable: a folder for the cache, or ``off`` to turn it off."""

OFF = ("0", "off", "false", "no", "none")
"""Values of :data:`ENV` that turn the cache off."""

MIN_COMPILE_SECONDS = 0.0
"""Programs that compiled faster than this are not written (JAX's default is 1 s, which would
leave out most of the engine's programs: each compiles in 0.1-2 s on CPU)."""

_SUFFIX = "-cache"
_DIGEST = 32  # bytes of SHA-256 appended to each entry

_state: dict = {"path": None, "fresh": 0}


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/rabrl_jax/xla/jax-<version>`` (``~/.cache/...`` without XDG)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    import jaxlib

    version = f"jax-{jax.__version__}-jaxlib-{jaxlib.__version__}"
    return Path(base) / "rabrl_jax" / "xla" / version


def cache_disabled_by_env() -> bool:
    """Whether :data:`ENV` turns the cache off."""
    return os.environ.get(ENV, "").strip().lower() in OFF


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default: :data:`ENV`, else
    :func:`default_cache_dir`), for this process. Call it before the first computation: JAX
    decides on the cache when it compiles its first program.

    Safe to call several times (later calls with the same folder do nothing). With
    ``RABRL_JAX_CACHE=off`` it does nothing and returns ``None``; a folder that cannot be
    created leaves the cache off (returns ``None``) instead of failing.

    Returns:
      The cache folder, or ``None`` when the cache is off.
    """
    if cache_disabled_by_env():
        return None
    env = os.environ.get(ENV, "").strip()
    folder = Path(path) if path is not None else (Path(env) if env else default_cache_dir())
    folder = folder.expanduser()
    if _state["path"] == folder:
        return folder
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    _install(folder)
    _state["path"] = folder
    return folder


def current_folder() -> Path | None:
    """The folder :func:`enable_compilation_cache` turned on in this process, or ``None``."""
    return _state["path"]


@contextlib.contextmanager
def fresh_compiles():
    """Inside, programs are compiled afresh instead of read from the cache (they are still
    written to it): :mod:`rabrl_jax.engine.programs` serialises only fresh compiles."""
    _state["fresh"] += 1
    try:
        yield
    finally:
        _state["fresh"] -= 1


def disable_compilation_cache() -> None:
    """Turn the persistent cache off for this process (programs already loaded stay)."""
    jax.config.update("jax_compilation_cache_dir", None)
    _reset()
    _state["path"] = None


def _install(folder: Path) -> None:
    """Put a :class:`SafeFileCache` in place of JAX's file cache (where this jax exposes it;
    otherwise JAX's own cache in the same folder is used)."""
    try:
        from jax._src import compilation_cache as cc
    except ImportError:  # pragma: no cover - other jax layouts: JAX's own file cache
        return
    _reset()
    if hasattr(cc, "_cache") and hasattr(cc, "_cache_initialized"):
        cc._cache = SafeFileCache(folder)
        cc._cache_initialized = True


def _reset() -> None:
    with contextlib.suppress(Exception):
        from jax._src import compilation_cache as cc

        cc.reset_cache()


try:
    from jax._src.compilation_cache_interface import CacheInterface as _Base
except ImportError:  # pragma: no cover
    _Base = object


class SafeFileCache(_Base):
    """A folder of entries ``<key>-cache``: the value followed by its SHA-256. Writes go to a
    temporary file renamed into place (atomic on POSIX, so readers in other processes see the
    whole entry or none); a read whose digest does not match removes the entry and misses."""

    def __init__(self, path: str | os.PathLike):
        self.path = self._path = Path(path)
        self.path.mkdir(parents=True, exist_ok=True)

    def _file(self, key: str) -> Path:
        if not key or "/" in key or key.startswith("."):
            raise ValueError(f"bad cache key {key!r}")
        return self.path / f"{key}{_SUFFIX}"

    def get(self, key: str) -> bytes | None:
        if _state["fresh"]:
            return None
        f = self._file(key)
        try:
            data = f.read_bytes()
        except OSError:
            return None
        value, digest = data[:-_DIGEST], data[-_DIGEST:]
        if len(data) <= _DIGEST or hashlib.sha256(value).digest() != digest:
            with contextlib.suppress(OSError):
                f.unlink()
            return None
        return value

    def put(self, key: str, value: bytes) -> None:
        f = self._file(key)
        if f.exists():
            return
        try:
            fd, tmp = tempfile.mkstemp(dir=self.path, prefix=".tmp-", suffix=_SUFFIX)
        except OSError:
            return
        try:
            with os.fdopen(fd, "wb") as out:
                out.write(value)
                out.write(hashlib.sha256(value).digest())
            os.replace(tmp, f)
        except OSError:
            with contextlib.suppress(OSError):
                os.unlink(tmp)

    def remove(self, key: str) -> None:
        """Remove the entry of ``key`` (if any)."""
        with contextlib.suppress(OSError):
            self._file(key).unlink()

    def clear(self) -> None:
        for f in self.path.glob(f"*{_SUFFIX}"):
            with contextlib.suppress(OSError):
                f.unlink()
