"""Compiled solve programs kept on disk, loaded by a later process instead of traced again.

JAX's persistent cache (:mod:`rabrl_jax.engine.compile_cache`) saves the XLA compile, but its
key is the lowered program: a process must still trace the solver (about a second for a
posterior's program) and lower it before it can look the program up. With the cache on, the
programs of :func:`rabrl_jax.engine.devices.batch_map` are also kept whole, executable and
argument structure, in ``<cache folder>/programs``, under a key of everything that determines
them: the program's name (the solve's static description, compiler options and devices), the
structure, shapes and dtypes of its arguments, the jax/jaxlib versions, the backend and its
devices, the host CPU, the JAX settings that change a trace (x64, matmul precision, dtype
promotion), ``XLA_FLAGS`` and a hash of the engine's source. A warm process reads the entry
and calls it: no trace, no lowering.

An entry is written only after a fresh compile (never from a program JAX read back from its
own cache, which this jaxlib does not serialise whole; JAX's cache itself writes nothing for a
program the store keeps), and only for a program whose kind is known to read back here: the
first program of each kind in a folder (the same function, compiler options, devices, argument
structure and types, and environment below; shapes and the solve's static description apart)
is read back from its bytes and run a second time on the arguments it was compiled for, and
the check's outcome is kept in the folder (a ``checked-*`` entry): bit-identical results, and
the programs of that kind are written from then on without that second run; different results
or a read back that fails, and no program of that kind is written (they are compiled with
JAX's own cache). What a read back can get wrong is fixed by the kind, not by a program's
shapes or constants: the devices it is loaded onto (a one-device program read back onto every
device expects one shard per device, and fails), the argument and result structure, the
shardings; the machine code is stored as compiled. A program that cannot be serialised (host
callbacks, closed-over constants) is never written. Entries go through
:class:`~rabrl_jax.engine.compile_cache.SafeFileCache` (atomic rename, SHA-256), so processes
sharing the folder never read half an entry; an entry that is damaged, cannot be loaded, or
fails when first called is removed and the program compiled again: the run goes on.

Entries hold pickled JAX executables, so they are read only from a folder that the user owns
and no one else can write (:func:`private_folder`; the default, ``$XDG_CACHE_HOME/rabrl_jax``,
is); in any other folder the programs are compiled in memory and nothing is written.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import io
import os
import pickle
import platform
import sys
import warnings
from pathlib import Path

import jax
import numpy as np

from rabrl_jax.engine import compile_cache

SUBFOLDER = "programs"
"""Subfolder of the compilation cache's folder holding the programs."""

_memo: dict = {}


def cached_call(jitted, name: str, *args):
    """``jitted(*args)``, through a program read from disk when the compilation cache is on.

    Args:
      jitted: a ``jax.jit``-ed function whose program depends only on ``name`` and the
        arguments' structure, shapes and dtypes.
      name: a stable description of everything else that determines the program (the
        function, its static configuration, compiler options, devices).

    Returns:
      What ``jitted(*args)`` returns (the same numbers: the same executable).
    """
    folder = compile_cache.current_folder()
    if folder is None or jax.config.jax_disable_jit:
        return jitted(*args)
    leaves, tree = jax.tree.flatten(args)
    sig = (name, str(tree), tuple(_aval(x) for x in leaves))
    exe = _memo.get((jitted, sig))
    if exe is None:
        exe, out = _load_or_compile(jitted, sig, args, folder)
        _memo[jitted, sig] = exe
        if out is not None:
            return out
    return exe(*args)


def clear_memory() -> None:
    """Forget the programs this process has loaded and the checks it has read (the next call
    reads the disk again)."""
    _memo.clear()
    _verdicts.clear()


def entry_key(sig) -> str:
    """The file name (without suffix) of a program's entry: a SHA-256 of its description."""
    text = repr((sig, _environment(), _constants()))
    return "program-" + hashlib.sha256(text.encode()).hexdigest()


def private_folder(path: Path) -> bool:
    """Whether only this user can have written ``path``'s entries: the folder is owned by the
    user and writable by no one else. Entries are pickled executables, read back only from such
    a folder; in any other one the programs are compiled in memory as without the folder."""
    if not hasattr(os, "getuid"):  # no POSIX owners (Windows): the user's own profile folder
        return True
    try:
        st = os.stat(path)
    except OSError:
        return False
    return st.st_uid == os.getuid() and not st.st_mode & 0o022


_noted: set = set()


def _note_not_private(path: Path) -> None:
    """Say once per process and folder why the programs are compiled in memory every run."""
    if str(path) in _noted:
        return
    _noted.add(str(path))
    warnings.warn(
        f"rabrl_jax: compiled programs are not kept in {path}: the folder is not owned by this "
        "user or others can write to it, so the stored programs (pickled executables) are "
        "neither read nor written there and every process compiles them again; make it "
        f"private (chmod go-w '{path}') or choose another cache folder",
        RuntimeWarning,
        stacklevel=2,
    )


def _aval(x):
    """``(kind, shape, dtype)`` of one argument leaf: its type matters too (a Python scalar
    is weakly typed; a jax array carries its sharding)."""
    if isinstance(x, jax.Array):
        return ("jax", x.shape, str(x.dtype), str(x.sharding), x.weak_type)
    if isinstance(x, (bool, int, float, complex)):
        return ("py", type(x).__name__)
    a = np.asarray(x)
    return ("np", a.shape, str(a.dtype))


def _load_or_compile(jitted, sig, args, folder: Path):
    """``(executable, output or None)``: the entry of ``sig`` read back and run, else a fresh
    compile and its output on ``args``, written when the programs of its kind read back
    (:func:`_kind_round_trips`)."""
    store = compile_cache.SafeFileCache(folder / SUBFOLDER)
    if not private_folder(store.path):
        _note_not_private(store.path)
        return jitted, None
    key = entry_key(sig)
    data = store.get(key)
    if data is not None:
        try:  # a stale, unreadable or failing entry: removed, compiled again
            exe = _deserialize(data)
            return exe, exe(*args)
        except Exception:  # noqa: BLE001
            store.remove(key)
    lowered = jitted.lower(*args)
    kind = kind_key(sig)
    if _verdict(store, kind) is False:  # its kind does not read back here: JAX's cache serves
        compiled = lowered.compile()
        return compiled, compiled(*args)
    with compile_cache.fresh_compiles(), _no_jax_cache_write():
        compiled = lowered.compile()
    out = compiled(*args)
    try:
        data = _serialize(compiled)
    except Exception:  # noqa: BLE001 - this program cannot be kept (host callbacks, constants)
        return compiled, out
    if _kind_round_trips(store, kind, data, args, out):
        store.put(key, data)
    return compiled, out


def kind_key(sig) -> str:
    """The name of the check entry shared by the programs of one kind: the same function,
    compiler options and devices, argument structure and types, in the same environment;
    shapes and the solve's static description (the numbers baked into the program) apart."""
    name, tree, avals = sig
    kinds = tuple(a if a[0] == "py" else a[:1] + a[2:] for a in avals)
    head, _, tail = name.partition(" | ")
    text = repr((head.partition("(")[0], tail, tree, kinds, _environment()))
    return "checked-" + hashlib.sha256(text.encode()).hexdigest()


_verdicts: dict = {}
_SAME, _DIFFERS = b"read back: same results", b"read back: differs or fails"


def _verdict(store, kind: str) -> bool | None:
    """Whether the programs of ``kind`` read back from their bytes give the compiled
    program's results here (``None``: not checked yet)."""
    memo = (str(store.path), kind)
    if memo not in _verdicts:
        found = store.get(kind)
        _verdicts[memo] = {_SAME: True, _DIFFERS: False}.get(found)
    return _verdicts[memo]


def _kind_round_trips(store, kind: str, data: bytes, args, out) -> bool:
    """Whether entries of ``kind`` are written: the first program of a kind in a store is read
    back from ``data`` and run again on ``args``; bit-identical results to the compiled
    program's ``out`` (or a read back that fails) are recorded for the kind, so the later
    programs of the kind are written (or compiled without the store) without that second
    run."""
    known = _verdict(store, kind)
    if known is not None:
        return known
    try:
        again = _deserialize(data)(*args)
        same = _same(jax.device_get(out), jax.device_get(again))
    except Exception:  # noqa: BLE001 - it does not read back here
        same = False
    store.remove(kind)  # a whole entry of an unknown verdict is replaced
    store.put(kind, _SAME if same else _DIFFERS)
    _verdicts[str(store.path), kind] = same
    return same


def _no_jax_cache_write():
    """JAX's persistent cache writes nothing inside (its entry of a program the store keeps
    would never be read: the store compiles afresh); it is still read outside."""
    try:
        from jax._src import config

        return config.persistent_cache_min_compile_time_secs(float("inf"))
    except (ImportError, AttributeError):  # pragma: no cover - other jax layouts: JAX writes
        return contextlib.nullcontext()


def _serialize(compiled) -> bytes:
    """The program's bytes: JAX's serialised executable, its argument and result structure and
    the ids of the devices it runs on (read back onto those, not onto all devices)."""
    from jax.experimental import serialize_executable

    payload, in_tree, out_tree = serialize_executable.serialize(compiled)
    devices = tuple(d.id for d in compiled.runtime_executable().local_devices())
    with io.BytesIO() as f:
        pickle.dump((payload, in_tree, out_tree, devices), f, protocol=pickle.HIGHEST_PROTOCOL)
        return f.getvalue()


def _deserialize(data: bytes):
    from jax.experimental import serialize_executable

    payload, in_tree, out_tree, ids = pickle.loads(data)
    by_id = {d.id: d for d in jax.devices()}
    devices = [by_id[i] for i in ids]
    return serialize_executable.deserialize_and_load(
        payload, in_tree, out_tree, execution_devices=devices
    )


def _same(a, b) -> bool:
    la, ta = jax.tree.flatten(a)
    lb, tb = jax.tree.flatten(b)
    return ta == tb and all(
        x.dtype == y.dtype and np.array_equal(x, y, equal_nan=True)
        for x, y in zip(map(np.asarray, la), map(np.asarray, lb), strict=True)
    )


def _environment() -> tuple:
    """What besides a program's own description selects its executable: the JAX settings
    that change a trace (read at each call: they can change), and :func:`_installation`."""
    cfg = jax.config
    return (
        bool(cfg.jax_enable_x64),
        str(cfg.jax_default_matmul_precision),
        str(cfg.jax_numpy_dtype_promotion),
        os.environ.get("XLA_FLAGS", ""),
    ) + _installation()


SHAPING = ("convergence", "evaluate", "forward", "grid", "likelihood", "line", "linear")
SHAPING += ("simulate", "solver", "spec")
"""The modules of :mod:`rabrl_jax.engine.mdp` whose constants shape the solve programs."""


def _constants() -> tuple:
    """The solver's module constants (``SCALED_BLOCK``, ``UNROLL``, ...) as they are now: a
    benchmark may change them at run time, and they shape the traced programs."""
    out = []
    for mod_name in SHAPING:
        module = importlib.import_module(f"rabrl_jax.engine.mdp.{mod_name}")
        for k, v in sorted(vars(module).items()):
            if k.isupper() and isinstance(v, (bool, int, float, str)):
                out.append((mod_name, k, v))
    return tuple(out)


@functools.lru_cache(maxsize=1)
def _installation() -> tuple:
    """Versions, backend, devices, host CPU and the library's source (computed once)."""
    import jaxlib

    backend = jax.devices()[0].client
    return (
        jax.__version__,
        jaxlib.__version__,
        sys.version_info[:2],
        backend.platform,
        backend.platform_version,
        tuple((d.id, d.device_kind) for d in jax.devices()),
        _host_cpu(),
        _source_hash(),
    )


def _host_cpu() -> str:
    """The host CPU's model and instruction-set flags (XLA:CPU compiles for them)."""
    try:
        with open("/proc/cpuinfo") as f:
            lines = [ln for ln in f if ln.startswith(("model name", "flags"))]
        return hashlib.sha256("".join(sorted(set(lines))).encode()).hexdigest()
    except OSError:
        return f"{platform.machine()} {platform.processor()}"


def _source_hash() -> str:
    """SHA-256 of every ``.py`` file of ``rabrl_jax.engine`` (path and contents): the solve
    programs are traced from the engine alone, so editing the CLI, nav or the tests keeps
    them."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()
