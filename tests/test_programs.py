"""Solve programs kept on disk (rabrl_jax.engine.programs): a program read back gives the
same numbers as the traced one, a one-device program among two devices is kept too, each kind of
program is read back and run a second time once per folder (a kind that does not read back is
not kept), a damaged, unreadable, stale or failing entry is compiled again (the run goes on),
the key follows what determines the program, and two processes can share a folder."""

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


def _posterior(features=2, **settings):
    phi, pas, rng = ref.random_map(0, 6, 6, features)
    demos = [ref.random_walk_demo(pas, rng, 5) for _ in range(2)]
    mdp = rj.GridMDP(phi, pas, dtype=np.float64)
    space = rj.RewardSpace([-1, 0, 1], features)
    post = rj.discrete_posterior(mdp, demos, space, beta=0.5, **settings)
    return np.asarray(post.log_prob), np.asarray(post.demo_log_likelihood)


def _entries(folder):
    return sorted((folder / programs.SUBFOLDER).glob("program-*"))


def _checks(folder):
    return sorted((folder / programs.SUBFOLDER).glob("checked-*"))


def _counting(monkeypatch, name):
    """Count the calls of ``programs.<name>`` (still called)."""
    calls = []
    original = getattr(programs, name)

    def counted(*args):
        calls.append(1)
        return original(*args)

    monkeypatch.setattr(programs, name, counted)
    return calls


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


@pytest.mark.skipif(len(jax.devices()) < 2, reason="two devices (tests/conftest.py)")
def test_a_one_device_program_among_two_devices_is_kept(folder):
    first = _posterior(devices=1)  # compiled, checked, written
    (entry,) = _entries(folder)
    programs.clear_memory()
    _same(_posterior(devices=1), first)  # read back onto its one device, not onto both
    assert len(_entries(folder)) == 1


def test_each_kind_is_read_back_once_per_folder(folder, traced, monkeypatch):
    loads = _counting(monkeypatch, "_deserialize")
    _same(_posterior(), traced)  # the kind's first program: read back and run again
    assert len(loads) == 1 and len(_checks(folder)) == 1
    programs.clear_memory()  # the check is read from the folder, not from this process
    wider = _posterior(features=3)  # other shapes, the same kind: written without a second run
    assert len(loads) == 1 and len(_entries(folder)) == 2 and len(_checks(folder)) == 1
    programs.clear_memory()
    _same(_posterior(features=3), wider)  # the entry written unchecked reads back the same
    _same(_posterior(), traced)
    assert len(loads) == 3


def test_a_kind_that_does_not_read_back_is_not_kept(folder, traced, monkeypatch):
    monkeypatch.setattr(programs, "_same", lambda a, b: False)  # as if the results differed
    _same(_posterior(), traced)
    assert not _entries(folder) and len(_checks(folder)) == 1
    monkeypatch.undo()
    programs.clear_memory()
    saved = _counting(monkeypatch, "_serialize")
    wider = _posterior(features=3)  # the same kind: compiled without the store
    programs.clear_memory()
    _same(_posterior(features=3), wider)
    assert not saved and not _entries(folder)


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


@pytest.mark.parametrize("damage", ["flip", "truncate", "not a program", "another program"])
def test_a_damaged_entry_is_compiled_again(folder, traced, damage):
    _posterior()
    (entry,) = _entries(folder)
    data = bytearray(entry.read_bytes())
    if damage == "flip":
        data[len(data) // 2] ^= 0xFF
        entry.write_bytes(bytes(data))
    elif damage == "truncate":
        entry.write_bytes(bytes(data[: len(data) // 3]))
    else:  # a whole entry (its digest matches): not a program, or one that fails when called
        key = entry.name[: -len("-cache")]
        entry.unlink()
        other = jax.jit(lambda x: x + 1).lower(np.ones(3)).compile()
        value = programs._serialize(other) if damage == "another program" else b"not a program"
        cc.SafeFileCache(entry.parent).put(key, value)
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
