"""The persistent compilation cache (rabrl_jax.engine.compile_cache): entries are written whole,
read back by a later compile, a damaged entry is a miss (compiled again, same result), the
environment variable turns it off, and two processes can share one folder."""

import hashlib
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rabrl_jax.engine import compile_cache as cc


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """A fresh cache folder for this test; the process's previous cache setting is restored."""
    monkeypatch.delenv(cc.ENV, raising=False)
    before_dir = jax.config.jax_compilation_cache_dir
    before_state = cc._state["path"]
    before_min = jax.config.jax_persistent_cache_min_compile_time_secs
    folder = cc.enable_compilation_cache(tmp_path / "xla")
    yield folder
    cc.disable_compilation_cache()
    jax.config.update("jax_persistent_cache_min_compile_time_secs", before_min)
    if before_state is not None:
        cc.enable_compilation_cache(before_state)
    elif before_dir is not None:
        jax.config.update("jax_compilation_cache_dir", before_dir)


def _program(scale: float):
    """A fresh jitted function each call (no in-memory hit), the same program each time."""

    def cached_probe(x):
        return jax.lax.fori_loop(0, 3, lambda _, y: jnp.tanh(y) * scale + x, x)

    return jax.jit(cached_probe)


def _entries(folder):
    return sorted(p for p in folder.iterdir() if "cached_probe" in p.name)


def test_entry_is_written_with_its_digest_and_read_back(cache_dir):
    x = jnp.arange(7.0)
    want = np.asarray(_program(0.5)(x))
    (entry,) = _entries(cache_dir)
    data = entry.read_bytes()
    assert hashlib.sha256(data[:-32]).digest() == data[-32:]
    assert cc.SafeFileCache(cache_dir).get(entry.name[: -len("-cache")]) == data[:-32]
    np.testing.assert_array_equal(np.asarray(_program(0.5)(x)), want)


@pytest.mark.parametrize("damage", ["flip", "truncate", "empty"])
def test_damaged_entry_is_a_miss_not_an_error(cache_dir, damage):
    x = jnp.arange(5.0)
    want = np.asarray(_program(0.25)(x))
    (entry,) = _entries(cache_dir)
    data = bytearray(entry.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0xFF
    elif damage == "truncate":
        data = data[: len(data) // 3]
    else:
        data = bytearray()
    entry.write_bytes(bytes(data))
    key = entry.name[: -len("-cache")]
    assert cc.SafeFileCache(cache_dir).get(key) is None
    assert not entry.exists()  # removed, so that the next compile writes it again
    np.testing.assert_array_equal(np.asarray(_program(0.25)(x)), want)
    assert _entries(cache_dir)  # written again


def test_env_turns_it_off_and_names_the_folder(tmp_path, monkeypatch):
    monkeypatch.setenv(cc.ENV, "off")
    assert cc.cache_disabled_by_env()
    assert cc.enable_compilation_cache(tmp_path / "never") is None
    assert not (tmp_path / "never").exists()
    monkeypatch.setenv(cc.ENV, "")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cc.default_cache_dir().is_relative_to(tmp_path / "xdg" / "rabrl_jax")


def test_unwritable_folder_leaves_the_cache_off(tmp_path, monkeypatch):
    monkeypatch.delenv(cc.ENV, raising=False)
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert cc.enable_compilation_cache(blocker / "sub") is None


_WORKER = textwrap.dedent(
    """
    import importlib.util, sys
    spec = importlib.util.spec_from_file_location("cc", sys.argv[1])
    cc = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cc)
    cc.enable_compilation_cache(sys.argv[2])
    import jax, jax.numpy as jnp
    def shared_probe(x):
        return jax.lax.fori_loop(0, 4, lambda _, y: jnp.sin(y) + x, x)
    print(float(jax.jit(shared_probe)(jnp.arange(6.0)).sum()))
    """
)


def test_two_processes_share_one_folder(tmp_path):
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    cmd = [sys.executable, "-c", _WORKER, cc.__file__, str(tmp_path / "shared")]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=300)[0].strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0] == outs[1]
    third = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert third.returncode == 0 and third.stdout.strip() == outs[0]
    assert not list((tmp_path / "shared").glob(".tmp-*"))
