"""The sweep store shared by sweeps running at once (engine/sweep/store.py, run.py): processes
dividing the chunks, sweeps without ``processes`` taking them from both ends, claims, tokens."""

import os
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from test_sweep import CHUNK, _problem, _run, _same

from rabrl_jax.engine import exact
from rabrl_jax.engine.sweep.store import ChunkStore


@pytest.fixture(scope="module")
def problem():
    return _problem()


@pytest.fixture(scope="module")
def reference(problem):
    return _run(problem)


def test_two_processes_share_a_store(problem, reference, tmp_path):
    store = tmp_path / "shared"
    out = {}

    def other():
        out["r"] = _run(problem, store=store, processes=(1, 2), wait_timeout=60)

    t = threading.Thread(target=other)
    t.start()
    mine = _run(problem, store=store, processes=(0, 2), wait_timeout=60)
    t.join(120)
    n = reference.stats.num_chunks
    assert mine.stats.computed_chunks + out["r"].stats.computed_chunks == n
    _same(mine, reference)
    _same(out["r"], reference)
    with pytest.raises(ValueError, match="needs a store"):
        _run(problem, processes=(0, 2))


@pytest.mark.parametrize("count", [2, 3])
def test_sweeps_without_processes_share_the_chunks(
    problem, reference, tmp_path, monkeypatch, count
):
    """The same sweep started two or three times on one store (no ``processes``): one takes
    the chunks in order, the others in reverse, each skipping those the others saved and
    claimed, so together they solve each chunk once; no token or claim is left and every
    result is exact."""
    from rabrl_jax.engine.sweep import run as sweep_run

    monkeypatch.setattr(sweep_run, "REFRESH_SECONDS", 0.0)
    store = tmp_path / "shared"
    out = {}
    threads = [
        threading.Thread(target=lambda k=k: out.update({k: _run(problem, store=store)}))
        for k in range(1, count)
    ]
    for t in threads:
        t.start()
    out[0] = _run(problem, store=store)
    for t in threads:
        t.join(120)
    solved = [out[k].stats.computed_chunks for k in range(count)]
    assert sum(solved) == reference.stats.num_chunks, solved
    assert not (store / "forward.token").exists()
    assert not list(store.glob("claim-*"))
    for k in range(count):
        _same(out[k], reference)


def _claim_of(store, chunk_name: str):
    from rabrl_jax.engine.sweep.store import claim_name

    return store / claim_name(chunk_name)


def test_a_claimed_chunk_is_left_to_its_sweep_and_a_dead_ones_claim_is_taken(
    problem, reference, tmp_path, monkeypatch
):
    """A chunk claimed by a live sweep is solved last and only once that sweep is gone (here:
    its claim names a process of this host that has ended, then one that never ran); another
    host's claim is taken over only once it is older than the stale age."""
    import socket

    from rabrl_jax.engine.sweep import run as sweep_run

    store = tmp_path / "claims"
    plain = _saved_order(problem, store, monkeypatch)
    assert len(plain) > 2
    for f in store.glob("chunk-*.npz"):
        f.unlink()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    claim = _claim_of(store, plain[0])
    claim.write_text(f"{socket.gethostname()} {live.pid}")
    calls = []
    real_sleep = time.sleep

    def waiting(seconds):  # the live sweep ends while this one waits for its chunk
        calls.append(seconds)
        if len(calls) == 3:
            live.kill()
            live.wait()
        real_sleep(0.01)

    monkeypatch.setattr(sweep_run.time, "sleep", waiting)
    order = _saved_order(problem, store, monkeypatch)
    assert len(calls) >= 3 and order == plain[1:] + plain[:1]  # the claimed chunk came last
    assert not claim.exists()
    r = _run(problem, store=store)
    assert r.stats.computed_chunks == 0
    _same(r, reference)

    # another host's claim: waited for until it is older than the stale age
    (store / plain[0]).unlink()
    claim.write_text("another-host 12345")
    monkeypatch.setattr(sweep_run, "STALE_SECONDS", 0.5)
    calls.clear()
    t0 = time.monotonic()
    assert _saved_order(problem, store, monkeypatch) == plain[:1]
    assert time.monotonic() - t0 >= 0.5 and calls and not claim.exists()


def _saved_order(problem, store, monkeypatch) -> list[str]:
    """The names of the chunks a sweep saves, in order."""
    real, order = ChunkStore.save, []

    def recording(self, chunk):
        order.append(real(self, chunk))
        return order[-1]

    monkeypatch.setattr(ChunkStore, "save", recording)
    _run(problem, store=store)
    monkeypatch.setattr(ChunkStore, "save", real)
    return order


def _solve_order(problem, store, monkeypatch) -> list[float]:
    """The first scaled weight vector of every chunk a sweep solves, in order."""
    real, order = exact.solve_batch, []

    def recording(mdp, arrays, thetas, *a, **kw):
        order.append(tuple(np.asarray(thetas[0]).tolist()))
        return real(mdp, arrays, thetas, *a, **kw)

    monkeypatch.setattr(exact, "solve_batch", recording)
    _run(problem, store=store)
    monkeypatch.setattr(exact, "solve_batch", real)
    return order


def test_forward_token_of_a_live_sweep_reverses_and_a_dead_ones_is_taken(
    problem, tmp_path, monkeypatch
):
    import socket

    store = tmp_path / "s"
    plain = _solve_order(problem, store, monkeypatch)
    assert len(plain) > 2 and not (store / "forward.token").exists()

    def emptied(token_pid: int):  # the store without its chunks, the token of another sweep
        for f in store.glob("chunk-*.npz"):
            f.unlink()
        (store / "forward.token").write_text(f"{socket.gethostname()} {token_pid}")

    emptied(os.getppid())  # alive
    assert _solve_order(problem, store, monkeypatch) == plain[::-1]
    assert (store / "forward.token").read_text().endswith(f" {os.getppid()}")  # left alone
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    emptied(gone.pid)
    assert _solve_order(problem, store, monkeypatch) == plain
    assert not (store / "forward.token").exists()

    # the sweep that held it is killed while this one runs in reverse: its token is removed
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    emptied(live.pid)
    real = exact.solve_batch

    def killing(*a, **kw):
        if live.poll() is None:
            live.kill()
            live.wait()
        return real(*a, **kw)

    monkeypatch.setattr(exact, "solve_batch", killing)
    _run(problem, store=store)
    monkeypatch.setattr(exact, "solve_batch", real)
    assert not (store / "forward.token").exists()


def test_chunks_another_sweep_saves_meanwhile_are_not_solved(
    problem, reference, tmp_path, monkeypatch
):
    from rabrl_jax.engine.sweep import run as sweep_run

    full = tmp_path / "full"
    _run(problem, store=full)
    monkeypatch.setattr(sweep_run, "REFRESH_SECONDS", 0.0)
    store, real = tmp_path / "late", exact.solve_batch

    def and_the_other_sweep_saves_the_rest(*a, **kw):
        for f in full.glob("chunk-*.npz"):  # as if another sweep had saved them meanwhile
            (store / f.name).write_bytes(f.read_bytes())
        return real(*a, **kw)

    monkeypatch.setattr(exact, "solve_batch", and_the_other_sweep_saves_the_rest)
    res = _run(problem, store=store)
    assert res.stats.computed_chunks == 1
    assert res.stats.loaded_rows == res.stats.estimate.num_rows - CHUNK
    _same(res, reference)


def test_a_store_made_while_its_folder_is_checked_is_a_store(tmp_path, monkeypatch):
    """Three sweeps opening one new store at once: the manifest and a claim may appear between
    a sweep's test for the manifest and its listing of the folder; that folder is a store."""
    from rabrl_jax.engine.sweep import store as store_mod

    folder = tmp_path / "new"
    folder.mkdir()
    real_exists = os.path.exists

    def made_meanwhile(path):  # the manifest is missing when tested, then written at once
        if os.fspath(path).endswith(store_mod.MANIFEST) and not real_exists(path):
            (folder / "claim-3fd3333333333333-000000000-5421d951f6dc23e0").write_text("h 1 x")
            (folder / store_mod.MANIFEST).write_text("{}")
            return False
        return real_exists(path)

    monkeypatch.setattr(store_mod.os.path, "exists", made_meanwhile)
    store_mod.check_folder(folder)  # no "not empty and has no manifest.json"
    monkeypatch.setattr(store_mod.os.path, "exists", real_exists)
    (folder / store_mod.MANIFEST).unlink()
    with pytest.raises(ValueError, match="not empty and has no manifest.json"):
        store_mod.check_folder(folder)  # a claim without a store: not a store
