"""Tests of ``rabrl sweep`` on a tiny saved scenario: the table, the heatmaps, resuming from the
store, and one-line errors."""

import csv
import os

import numpy as np
import pytest

import rabrl_jax
from rabrl_jax import cli
from rabrl_jax.cli.commands import sweep as sweep_command

scenario = pytest.importorskip("rabrl_jax.scenarios")


@pytest.fixture(scope="module")
def scenario_dir(tmp_path_factory):
    labels = np.array(
        [
            [0, 0, 1, 1, 1, 1, 1],
            [0, 0, 1, 0, 0, 0, 1],
            [0, 2, 2, 2, 0, 0, 1],
            [1, 1, 2, 2, 2, 0, 1],
            [1, 1, 1, 0, 2, 0, 1],
            [1, 1, 1, 1, 1, 1, 1],
        ]
    )
    mdp = rabrl_jax.GridMDP(np.eye(3)[labels], resolution=0.5, dtype=np.float64)
    demos = (
        rabrl_jax.Demonstration([(5, 0), (5, 1), (5, 2), (5, 3), (5, 4), (5, 5)]),
        rabrl_jax.Demonstration([(0, 2), (0, 3), (0, 4), (0, 5), (1, 6), (2, 6)]),
    )
    tests = (scenario.TestCase("T1", (2, 0), (2, 5)), scenario.TestCase("T2", (4, 3), (1, 3)))
    scen = scenario.Scenario("tiny", ("grass", "asphalt", "mud"), mdp, demos, tests, "mud")
    d = tmp_path_factory.mktemp("scen")
    scenario.save_scenario(scen, d)
    return d


def test_cli_writes_table_and_heatmaps(scenario_dir, tmp_path, capsys, monkeypatch):
    out, store = tmp_path / "out", tmp_path / "store"
    argv = ["sweep", str(scenario_dir), "--betas", "0.2:1.0:3", "--epsilons", "0.0:0.5:6"]
    argv += ["--values", "-1,0,1", "--out", str(out), "--store", str(store), "--float64"]
    assert cli.main(argv + ["--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "3 betas x 27 weight vectors" in text
    assert "of solving (rough), plus compilation" in text
    with np.load(out / "sweep.npz") as z:  # the step cost printed is the one used
        c = float(z["step_cost"])
    assert f"step cost {c:.3f} (the default for the largest beta, 1, for every beta)" in text
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 6
    assert [float(r["epsilon"]) for r in rows[:6]] == [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    for key in ("beta", "weight_mud", "entropy_grass", "risk", "path_length"):
        assert key in rows[0]
    for r in rows:
        assert -1.0 <= float(r["weight_mud"]) <= 1.0
        assert 0.0 <= float(r["risk"]) <= 1.0
    with open(out / "tests.csv") as f:
        assert len(list(csv.DictReader(f))) == 3 * 6 * 2
    for t in ("grass", "asphalt", "mud"):
        for kind in ("weight", "entropy"):
            png = out / f"{kind}_{t}.png"
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "risk.png").is_file() and (out / "path_length.png").is_file()
    with np.load(out / "sweep.npz") as z:
        assert z["log_prob"].shape == (3, 27)
        assert z["weights"].shape == (3, 6, 3) and z["risk"].shape == (3, 6, 2)
        assert list(z["terrains"]) == ["grass", "asphalt", "mud"]
    first = (out / "sweep.csv").read_text()
    # again with the same store: everything comes from it, and the table is identical (the
    # heatmaps, checked above, are not drawn again: only which ones would be)
    drawn = []
    monkeypatch.setattr(sweep_command, "heatmap", lambda grid, *a, **k: drawn.append(a[3]))
    assert cli.main(argv) == 0
    assert "0 chunk(s) solved" in capsys.readouterr().out
    assert (out / "sweep.csv").read_text() == first
    assert sorted(os.path.basename(p) for p in drawn) == sorted(p.name for p in out.glob("*.png"))


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--betas", "1:2", "--epsilons", "0:0.5:3"], "bad --betas"),
        (["--betas", "0.5", "--epsilons", "0:2:3"], "--epsilons must be in [0, 1], got 2"),
        (["--betas", "0.5", "--epsilons", "0.1", "--values", "1"], "at least 2 values"),
        (["--betas", "0.5", "--epsilons", "0.1", "--devices", "0"], "--devices must be >= 1"),
    ],
)
def test_cli_errors_are_one_line(scenario_dir, capsys, extra, message):
    assert cli.main(["sweep", str(scenario_dir)] + extra) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.startswith("rabrl sweep: error:") and message in err


def test_cli_store_of_other_inputs_is_refused(scenario_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(sweep_command, "heatmap", lambda *a, **k: None)  # drawn and checked above
    store = str(tmp_path / "st")
    base = ["sweep", str(scenario_dir), "--epsilons", "0.1", "--betas", "0.2:1.0:3"]
    # the same shapes as above (3 betas, 3 values): the kernel is compiled once
    base += ["--store", store, "--out", str(tmp_path / "o"), "--no-progress", "--float64"]
    assert cli.main(base + ["--values", "-1,0,1"]) == 0
    capsys.readouterr()
    assert cli.main(base + ["--values", "-1,0,2"]) == 2
    err = capsys.readouterr().err
    assert "other inputs (different: reward space" in err and len(err.strip().splitlines()) == 1


def test_cli_folder_that_is_not_a_store_is_refused_before_the_estimate(
    scenario_dir, tmp_path, capsys
):
    """A non-empty ``--store`` folder without a manifest is refused before the work estimate
    (nothing printed on stdout), naming what it found."""
    store = tmp_path / "notes"
    store.mkdir()
    (store / "todo.txt").write_text("x")
    argv = ["sweep", str(scenario_dir), "--epsilons", "0.1", "--betas", "0.5"]
    assert cli.main(argv + ["--store", str(store), "--out", str(tmp_path / "o")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "not empty and has no manifest.json (found 'todo.txt')" in err
    assert not (tmp_path / "o").exists()


def test_cli_missing_scenario(tmp_path, capsys):
    argv = ["sweep", str(tmp_path / "nope"), "--betas", "0.5", "--epsilons", "0.1"]
    assert cli.main(argv) == 2
    assert "scenario not found" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_village_small(tmp_path, capsys):
    out = tmp_path / "v"
    argv = ["sweep", "village-small", "--betas", "0.2:1.0:3", "--epsilons", "0.0:0.5:6"]
    assert cli.main(argv + ["--out", str(out), "--no-progress"]) == 0
    with open(out / "sweep.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 18
    assert all(0.0 <= float(r["risk"]) <= 1.0 and float(r["path_length"]) > 0 for r in rows)
    assert (out / "risk.png").is_file()
