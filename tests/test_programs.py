"""Solve programs kept on disk (rabrl_jax.engine.programs): a program read back gives the
same numbers as the traced one, a damaged, unreadable or stale entry is compiled again (the run
goes on), the key follows what determines the program, and two processes can share a folder."""

import os
import subprocess
import sys
import textwrap

import jax
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax.engine import compile_cache as cc
from rabrl_jax.engine import programs


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A fresh cache folder for this test; the process's previous cache setting is restored."""
    monkeypatch.delenv(cc.ENV, raising=False)
    before_dir = jax.config.jax_compilation_cache_dir
    before_state = cc.current_folder()
    programs.clear_memory()
    out = cc.enable_compilation_cache(tmp_path / "xla")
    yield out
    programs.clear_memory()
    cc.disable_compilation_cache()
    if before_state is not None:
        cc.enable_compilation_cache(before_state)
    elif before_dir is not None:
        jax.config.update("jax_compilation_cache_dir", before_dir)


def _posterior():
    phi, pas, rng = ref.random_map(0, 6, 6, 2)
    demos = [ref.random_walk_demo(pas, rng, 5) for _ in range(2)]
    mdp = rj.GridMDP(phi, pas, dtype=np.float64)
    post = rj.discrete_posterior(mdp, demos, rj.RewardSpace([-1, 0, 1], 2), beta=0.5)
    return np.asarray(post.log_prob), np.asarray(post.demo_log_likelihood)


def _entries(folder):
    return sorted((folder / programs.SUBFOLDER).glob("program-*"))


@pytest.fixture(scope="module")
def traced():
    """The posterior traced and compiled in this process (no program read from disk)."""
    before = cc.current_folder()
    cc.disable_compilation_cache()
    try:
        return _posterior()
    finally:
        if before is not None:
            cc.enable_compilation_cache(before)


def _same(a, b):
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_a_program_read_back_gives_the_traced_numbers(folder, traced):
    _same(_posterior(), traced)  # compiled, written
    (entry,) = _entries(folder)
    programs.clear_memory()
    before = entry.stat().st_mtime_ns
    _same(_posterior(), traced)  # read back from the entry
    assert entry.stat().st_mtime_ns == before


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")
def test_a_folder_others_can_write_is_never_read(folder, traced):
    _same(_posterior(), traced)
    (entry,) = _entries(folder)
    sub = entry.parent
    assert programs.private_folder(sub)
    os.chmod(sub, 0o777)
    try:
        assert not programs.private_folder(sub)
        programs.clear_memory()
        key = entry.name[: -len("-cache")]
        entry.unlink()
        cc.SafeFileCache(sub).put(key, b"planted by another user")  # a whole entry
        planted = entry.read_bytes()
        programs._noted.discard(str(sub))
        with pytest.warns(RuntimeWarning, match="not kept in .*others can write") as seen:
            _same(_posterior(), traced)
            programs.clear_memory()
            _same(_posterior(), traced)
        notes = [w for w in seen if "are not kept in" in str(w.message)]
        assert len(notes) == 1  # once per process and folder
        assert entry.read_bytes() == planted  # neither read (it would be replaced) nor written
    finally:
        os.chmod(sub, 0o755)


@pytest.mark.parametrize("damage", ["flip", "truncate", "not a program"])
def test_a_damaged_entry_is_compiled_again(folder, traced, damage):
    _posterior()
    (entry,) = _entries(folder)
    data = bytearray(entry.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0xFF
        entry.write_bytes(bytes(data))
    elif damage == "truncate":
        entry.write_bytes(bytes(data[: len(data) // 3]))
    else:  # a whole entry (its digest matches) that is not a program
        key = entry.name[: -len("-cache")]
        entry.unlink()
        cc.SafeFileCache(entry.parent).put(key, b"not a pickled executable")
    damaged = entry.read_bytes()
    programs.clear_memory()
    _same(_posterior(), traced)
    (again,) = _entries(folder)
    programs.clear_memory()
    _same(_posterior(), traced)  # the entry written again is whole
    assert again.read_bytes() != damaged


def test_the_key_follows_what_determines_the_program(monkeypatch):
    sig = ("probe", "tree", (("np", (3,), "float32"),))
    key = programs.entry_key(sig)
    assert key == programs.entry_key(sig)
    assert key != programs.entry_key(("probe", "tree", (("np", (4,), "float32"),)))
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", "") + " --xla_dump_to=/x")
    assert key != programs.entry_key(sig)
    monkeypatch.undo()
    from rabrl_jax.engine.mdp import linear

    monkeypatch.setattr(linear, "UNROLL", linear.UNROLL + 1)
    assert key != programs.entry_key(sig)
    monkeypatch.undo()
    with jax.enable_x64(not jax.config.jax_enable_x64):
        assert key != programs.entry_key(sig)
    assert key == programs.entry_key(sig)


_WORKER = textwrap.dedent(
    """
    import sys
    import numpy as np
    sys.path.insert(0, sys.argv[1])
    import reference as ref
    import rabrl_jax as rj
    rj.enable_compilation_cache(sys.argv[2])
    phi, pas, rng = ref.random_map(1, 5, 5, 2)
    mdp = rj.GridMDP(phi, pas, dtype=np.float32)
    demos = [ref.random_walk_demo(pas, rng, 4)]
    post = rj.discrete_posterior(mdp, demos, rj.RewardSpace([-1, 0, 1], 2), beta=0.5)
    print(np.asarray(post.log_prob).tobytes().hex())
    """
)


@pytest.mark.slow  # three processes that import JAX and compile (25 s on 2 busy cores)
def test_two_processes_share_one_folder(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != cc.ENV}
    here = os.path.dirname(__file__)
    cmd = [sys.executable, "-c", _WORKER, here, str(tmp_path / "shared")]
    procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env) for _ in range(2)]
    outs = [p.communicate(timeout=600)[0].strip() for p in procs]
    assert all(p.returncode == 0 for p in procs)
    assert outs[0] == outs[1]
    assert _entries(tmp_path / "shared")
    third = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert third.returncode == 0 and third.stdout.strip() == outs[0]
    assert not list((tmp_path / "shared").rglob(".tmp-*"))
