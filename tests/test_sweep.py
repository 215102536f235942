"""Tests of the sweep: sharding, the epsilon reuse, the chunk store, resume after a kill,
the guard rails. Tiny maps in float64; every sweep uses the same chunk shape so that JAX
compiles the kernel once per device count."""

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from typing import NamedTuple

import jax
import numpy as np
import pytest
from exactness import assert_same_numbers

import rabrl_jax
from rabrl_jax.engine import exact, priors
from rabrl_jax.engine.budget import bytes_per_vector
from rabrl_jax.engine.sweep import ExecutionSettings, estimate_sweep, sweep
from rabrl_jax.engine.sweep.store import ChunkStore, digest
from rabrl_jax.nav.evaluation import PathEvaluator


class _Test(NamedTuple):
    name: str
    start: tuple
    goal: tuple


CHUNK = 8
BETAS = [0.3, 1.0]
EPS = np.linspace(0.0, 0.5, 6)


def _problem():
    labels = np.array(
        [
            [0, 0, 1, 1, 1, 2, 2],
            [0, 0, 1, 1, 2, 2, 2],
            [0, 1, 1, 0, 0, 2, 1],
            [0, 1, 0, 0, 0, 1, 1],
            [1, 1, 0, 0, 0, 1, 1],
            [1, 1, 1, 0, 2, 2, 1],
        ]
    )
    mdp = rabrl_jax.GridMDP(np.eye(3)[labels], dtype=np.float64)
    demos = [
        rabrl_jax.Demonstration([(0, 0), (1, 0), (2, 0), (3, 1), (4, 2), (4, 3)]),
        rabrl_jax.Demonstration([(5, 6), (4, 5), (4, 4), (4, 3)]),
        rabrl_jax.Demonstration([(0, 6), (1, 5), (2, 4), (3, 3), (3, 2)]),
    ]
    space = rabrl_jax.RewardSpace([-1.0, 0.0, 1.0], 3)
    return mdp, demos, space


@pytest.fixture(scope="module")
def problem():
    return _problem()


def _run(problem, **kw):
    mdp, demos, space = problem
    kw.setdefault("betas", BETAS)
    kw.setdefault("epsilons", EPS)
    kw.setdefault("prior", priors.modified_uniform())
    kw.setdefault("chunk_size", CHUNK)
    kw.setdefault("devices", 2)
    return sweep(mdp, demos, space, **kw)


@pytest.fixture(scope="module")
def reference(problem):
    return _run(problem)


def _same(a, b):
    assert_same_numbers(a.posterior.log_prob, b.posterior.log_prob)
    assert_same_numbers(a.posterior.demo_log_likelihood, b.posterior.demo_log_likelihood)
    np.testing.assert_array_equal(a.weights, b.weights)
    assert_same_numbers(a.entropy, b.entropy)


def test_shapes_and_posterior(problem, reference):
    mdp, demos, space = problem
    r = reference
    B, E, D, K = len(BETAS), EPS.size, 3, 3
    assert r.posterior.log_prob.shape == (B, space.size)
    assert r.marginals.shape == (B, D, K)
    assert r.entropy.shape == (B, D)
    assert r.weights.shape == (B, E, D)
    assert r.risk is None and r.path_length is None
    np.testing.assert_allclose(r.marginals.sum(-1), 1.0)
    # the same posterior as discrete_posterior with the betas batched
    budget = (CHUNK // 2) * bytes_per_vector(mdp, 2)  # the same chunks: no compile
    p = rabrl_jax.discrete_posterior(
        mdp,
        demos,
        space,
        beta=BETAS,
        prior=priors.modified_uniform(),
        devices=2,
        memory_budget=budget,
    )
    np.testing.assert_allclose(r.posterior.log_prob, p.log_prob, rtol=0, atol=1e-12)
    np.testing.assert_allclose(r.weights, p.risk_averse_weights(EPS), atol=1e-12)
    assert r.stats.num_chunks == -(-B * space.size // CHUNK)
    assert r.stats.computed_chunks == r.stats.num_chunks
    assert 0 < r.stats.cell_action_updates <= r.stats.executed_updates
    rows = r.rows(["grass", "road", "mud"])
    assert len(rows) == B * E
    assert set(rows[0]) >= {"beta", "epsilon", "weight_mud", "entropy_grass"}


def test_sharded_equals_unsharded(problem, reference):
    assert len(jax.devices()) >= 2
    one = _run(problem, devices=1)
    assert one.stats.num_devices == 1 and reference.stats.num_devices == 2
    _same(one, reference)


def test_epsilon_sweep_needs_no_value_iteration(problem, reference, monkeypatch):
    calls = []
    real = exact.solve_batch

    def counting(mdp, arrays, thetas, *a, **kw):
        calls.append(thetas.shape[0])
        return real(mdp, arrays, thetas, *a, **kw)

    monkeypatch.setattr(exact, "solve_batch", counting)
    _, _, space = problem
    one_eps = _run(problem, epsilons=[0.1])
    n_one = len(calls)
    many_eps = _run(problem, epsilons=np.linspace(0, 1, 21))
    assert n_one == reference.stats.num_chunks
    assert len(calls) == 2 * n_one  # 21 epsilons cost exactly what 1 epsilon costs
    assert sum(calls[:n_one]) < len(BETAS) * space.size + CHUNK  # every row once (plus padding)
    np.testing.assert_array_equal(many_eps.posterior.log_prob, one_eps.posterior.log_prob)
    # further epsilons from a finished sweep: no solve at all
    before = len(calls)
    w = many_eps.select([0.0, 0.25, 0.9])
    assert len(calls) == before
    assert w.shape == (len(BETAS), 3, 3)
    np.testing.assert_array_equal(w[:, 0], many_eps.weights[:, 0])


def test_store_resume_is_exact(problem, reference, tmp_path):
    store = tmp_path / "store"
    full = _run(problem, store=store)
    _same(full, reference)
    files = sorted(p for p in store.iterdir() if p.name.startswith("chunk-"))
    assert len(files) == full.stats.num_chunks
    assert (store / "manifest.json").is_file()
    # a finished store: nothing is solved again
    again = _run(problem, store=store)
    assert again.stats.computed_chunks == 0
    assert again.stats.loaded_rows == full.stats.estimate.num_rows
    _same(again, reference)
    # lose some chunks, and resume with another chunk size and device count
    for p in files[1::2]:
        p.unlink()
    resumed = _run(problem, store=store, chunk_size=4, devices=1)
    assert 0 < resumed.stats.computed_chunks < resumed.stats.num_chunks
    assert 0 < resumed.stats.loaded_rows < full.stats.estimate.num_rows
    _same(resumed, reference)


def test_store_refuses_other_inputs(problem, tmp_path):
    mdp, demos, space = problem
    store = tmp_path / "s"
    _run(problem, store=store, betas=[0.3], step_cost=4.0)
    with pytest.raises(ValueError, match=r"other inputs \(different: demonstrations"):
        sweep(
            mdp,
            demos[:2],
            space,
            betas=[0.3],
            epsilons=EPS,
            prior=priors.uniform(),
            chunk_size=CHUNK,
            step_cost=4.0,
            store=store,
        )
    with pytest.raises(ValueError, match="different: reward space"):
        sweep(
            mdp,
            demos,
            rabrl_jax.RewardSpace([-1.0, 0.0, 2.0], 3),
            betas=[0.3],
            epsilons=EPS,
            prior=priors.uniform(),
            chunk_size=CHUNK,
            step_cost=4.0,
            store=store,
        )
    with pytest.raises(ValueError, match=r"different: step cost.*pass step_cost=4.0 to reuse"):
        _run(problem, store=store, betas=[0.3])  # the default c follows the largest beta
    # the prior and the epsilons are applied after the likelihoods: the store is reused
    other = _run(problem, store=store, betas=[0.3], step_cost=4.0, prior=priors.uniform())
    assert other.stats.computed_chunks == 0
    # a directory that is not a store
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty and has no manifest.json"):
        _run(problem, store=junk)


def test_store_reuses_rows_of_other_betas(problem, tmp_path):
    _, _, space = problem
    store = tmp_path / "s"
    first = _run(problem, store=store, betas=[1.0, 0.3], step_cost=4.0)
    more = _run(problem, store=store, betas=[0.3, 0.6, 1.0], step_cost=4.0)
    assert more.stats.loaded_rows == 2 * space.size  # 0.3 and 1.0 come from the store
    fresh = _run(problem, betas=[0.3, 0.6, 1.0], step_cost=4.0)
    _same(more, fresh)
    np.testing.assert_array_equal(more.posterior.log_prob[[2, 0]], first.posterior.log_prob)


def test_ctrl_c_keeps_finished_chunks(problem, reference, tmp_path, monkeypatch):
    real = exact.solve_batch
    calls = []

    def interrupted(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(exact, "solve_batch", interrupted)
    store = tmp_path / "s"
    with pytest.raises(KeyboardInterrupt):
        _run(problem, store=store)
    assert len([p for p in store.iterdir() if p.name.startswith("chunk-")]) == 2
    monkeypatch.setattr(exact, "solve_batch", real)
    resumed = _run(problem, store=store)
    assert resumed.stats.computed_chunks == reference.stats.num_chunks - 2
    _same(resumed, reference)


def test_store_damage_and_stale_tmp(problem, reference, tmp_path):
    store = tmp_path / "s"
    _run(problem, store=store)
    first = sorted(p for p in store.iterdir() if p.name.startswith("chunk-"))[0]
    first.write_bytes(b"not an npz")
    stale = store / ".chunk-x.npz.123.abcd.tmp"
    stale.write_bytes(b"partial")
    old = time.time() - 3600
    os.utime(stale, (old, old))
    fresh = store / ".chunk-y.npz.456.abcd.tmp"
    fresh.write_bytes(b"in flight")
    with pytest.warns(UserWarning, match="unreadable"):
        r = _run(problem, store=store)
    assert r.stats.computed_chunks == 1
    _same(r, reference)
    assert not stale.exists()  # left by a killed writer: removed
    assert fresh.exists()  # maybe another process's write in flight: kept


def test_chunk_store_atomic_write_leaves_no_partial_file(tmp_path):
    from rabrl_jax.engine.sweep.store import Chunk, atomic_write

    target = tmp_path / "x.bin"

    def boom(f):
        f.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(str(target), boom)
    assert list(tmp_path.iterdir()) == []
    s = ChunkStore(tmp_path / "st", {"a": "1"})
    c = Chunk(
        np.array([0.5, 0.5]),
        np.array([3, 4]),
        np.zeros((2, 1)),
        np.ones((2, 1), bool),
        np.full((2, 1), 3),
    )
    name = s.save(c)
    assert s.names() == [name]
    back = s.load(name, 1, 1)
    np.testing.assert_array_equal(back.iters, c.iters)
    np.testing.assert_array_equal(back.vectors, c.vectors)
    with pytest.warns(UserWarning, match="malformed"):
        assert s.load(name, 2, 1) is None  # another number of demonstrations: ignored


def test_guard_rails(problem):
    mdp, demos, space = problem
    big = rabrl_jax.RewardSpace(np.arange(16.0), 9)  # 6.9e10 vectors: refused before building
    huge_mdp = rabrl_jax.GridMDP(np.zeros((2, 3, 9)))
    with pytest.raises(ValueError, match=r"host memory.*pairs would fit"):
        sweep(
            huge_mdp, [[(0, 0), (1, 1)]], big, betas=[1.0], epsilons=[0.1], prior=priors.uniform()
        )
    with pytest.raises(ValueError, match=r"but 1.0 KiB is available; about \d+ .* would fit"):
        _run(problem, host_memory=1024)
    with pytest.raises(ValueError, match=r"sweep too long: estimated .* would fit"):
        _run(problem, max_seconds=1e-7)
    with pytest.raises(ValueError, match="set memory_budget >="):
        _run(problem, memory_budget=100, chunk_size=None)
    est = estimate_sweep(mdp, demos, space, betas=BETAS, chunk_size=CHUNK, devices=2)
    assert est.num_rows == len(BETAS) * space.size
    assert est.chunk % 2 == 0 and est.num_chunks * est.chunk >= est.num_rows
    assert est.num_goals == 2
    assert "solves" in est.summary()


def test_bad_inputs(problem):
    with pytest.raises(ValueError, match="epsilon"):
        _run(problem, epsilons=[1.5])
    with pytest.raises(ValueError, match="beta"):
        _run(problem, betas=[-1.0])
    mdp = problem[0]
    with pytest.raises(ValueError, match="dangerous"):
        PathEvaluator(mdp, [_Test("t", (0, 0), (5, 6))], None)
    for bad in ("mud", 3, -1):
        with pytest.raises(ValueError, match="not a feature index"):
            PathEvaluator(mdp, [_Test("t", (0, 0), (5, 6))], bad)
    with pytest.raises(ValueError, match="off the map or an obstacle"):
        PathEvaluator(mdp, [_Test("t", (0, 0), (9, 6))], 2)
    with pytest.raises(ValueError, match="tests is empty"):
        PathEvaluator(mdp, [], 2)
    with pytest.raises(ValueError, match="processes"):
        _run(problem, processes=(2, 2))
    with pytest.raises(TypeError, match="unknown sweep setting"):
        _run(problem, chunk=3)


def test_settings_object_equals_keywords(problem, reference):
    """``settings=ExecutionSettings(...)`` and the same fields as keywords give the same sweep."""
    mdp, demos, space = problem
    settings = ExecutionSettings(devices=2, chunk_size=CHUNK)
    r = sweep(
        mdp,
        demos,
        space,
        betas=BETAS,
        epsilons=EPS,
        prior=priors.modified_uniform(),
        settings=settings,
    )
    _same(r, reference)
    assert r.stats.chunk == reference.stats.chunk


def test_tests_risk_and_length(problem):
    tests = [_Test("T1", (0, 0), (5, 6)), _Test("T2", (5, 0), (0, 6))]
    mdp = problem[0]
    r = _run(problem, evaluate=PathEvaluator(mdp, tests, 2, reference=1.0))
    assert r.risk.shape == (len(BETAS), EPS.size, 2)
    assert r.path_length.shape == r.risk.shape
    assert np.all((r.risk >= 0) & (r.risk <= 1))
    assert np.all(r.path_length >= 5.0)
    assert r.test_names == ("T1", "T2")
    assert "risk" in r.rows()[0]
    # every cell against an independent plan on its own costmap: cost = 1 - w . phi + 1
    for b in range(len(BETAS)):
        for e in range(EPS.size):
            cost = 2.0 - mdp.features_np @ r.weights[b, e]
            for t, case in enumerate(tests):
                cells = rabrl_jax.plan(cost, case.start, case.goal)
                on = mdp.features_np[cells[:, 0], cells[:, 1], 2] > 0.5
                assert r.risk[b, e, t] == pytest.approx(on.mean())
                steps = np.hypot(*np.diff(cells, axis=0).T).sum()
                assert r.path_length[b, e, t] == pytest.approx(steps * mdp.resolution)


_KILL_SCRIPT = textwrap.dedent(
    """
    import sys, time
    import jax
    jax.config.update("jax_num_cpu_devices", 2)
    jax.config.update("jax_enable_x64", True)
    sys.path.insert(0, {tests!r})
    import test_sweep as t
    from rabrl_jax.engine import exact as P
    real = P.solve_batch
    def slow(*a, **k):
        out = real(*a, **k)
        time.sleep(0.3)
        return out
    P.solve_batch = slow
    t._run(t._problem(), store=sys.argv[1])
    print("finished")
    """
)


def test_resume_after_kill(problem, reference, tmp_path):
    store = tmp_path / "killed"
    script = tmp_path / "run.py"
    script.write_text(_KILL_SCRIPT.format(tests=os.path.dirname(__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([os.getcwd(), env.get("PYTHONPATH", "")])
    proc = subprocess.Popen(
        [sys.executable, str(script), str(store)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
    )
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None:
            if store.is_dir() and any(p.name.startswith("chunk-") for p in store.iterdir()):
                break
            time.sleep(0.02)
        assert proc.poll() is None, proc.communicate()[1].decode()[-2000:]
        os.kill(proc.pid, signal.SIGKILL)  # no chance to clean up: as a crash or kill -9
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == -signal.SIGKILL
    done = [p for p in store.iterdir() if p.name.startswith("chunk-")]
    assert 1 <= len(done) < reference.stats.num_chunks
    resumed = _run(problem, store=store)
    assert resumed.stats.loaded_rows >= CHUNK
    assert resumed.stats.computed_chunks == reference.stats.num_chunks - len(done)
    _same(resumed, reference)


def test_store_hash_is_stable(problem):
    """The store's key (and so its hash) is the one of format version 2: a store written before
    the sweep became a package is still accepted."""
    from rabrl_jax.engine.mdp import demo_arrays
    from rabrl_jax.engine.sweep import input_key

    mdp, demos, space = problem
    key = input_key(mdp, demo_arrays(mdp, demos), space, 1.5, mdp.static(None))
    # the store's key is a stable digest of everything that decides its numbers (the inputs
    # and the solver's stopping rule, with the solver that runs), so that a store computed
    # under other settings is recomputed, not trusted
    assert digest(json.dumps(dict(sorted(key.items())), sort_keys=True)) == (
        "d328793099a544df5a70ec4ee09eb2728bf7ff154ef9b046ee3f9b9ba590d77d"
    )


def test_an_evaluate_that_is_no_evaluator_is_refused(problem):
    # a plain function (no names) was called after the whole solve: AttributeError 'function'
    # object has no attribute 'names'; a scalar pair was broadcast over every test, silently
    with pytest.raises(ValueError, match=r"evaluate must be callable .* and have names"):
        _run(problem, evaluate=lambda w: (0.5, 10.0))
    mdp = problem[0]
    tests = [_Test("a", (0, 0), (5, 6)), _Test("b", (5, 0), (0, 6))]

    class Scalars:
        names = ("a", "b")

        def __call__(self, w):
            return 0.5, 10.0

    with pytest.raises(ValueError, match=r"return \(risk \[T\], path length \[T\]\) with T = 2"):
        _run(problem, evaluate=Scalars(), betas=[0.3], epsilons=[0.0])
    res = _run(problem, evaluate=PathEvaluator(mdp, tests, 2), betas=[0.3], epsilons=[0.0])
    assert res.risk.shape == (1, 1, 2)
