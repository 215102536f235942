"""The built-in village (§8) and the experiment's claim on the reduced village."""

from pathlib import Path

import numpy as np
import pytest

from rabrl_jax.engine.demonstrations import line_cells
from rabrl_jax.scenarios import village

ROOT = Path(__file__).resolve().parents[1]


def test_generation_is_seeded():
    a, b = village.generate(3, small=True), village.generate(3, small=True)
    np.testing.assert_array_equal(a.labels, b.labels)
    assert a.scenario.demos == b.scenario.demos
    full = village.generate(0)
    assert full.labels.shape[0] > a.labels.shape[0] and full.labels.shape[1] > a.labels.shape[1]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_layout(seed):
    vil = village.generate(seed, small=True)
    scen = vil.scenario
    lab = vil.labels
    assert scen.terrains == village.TERRAINS and scen.dangerous == "mud"
    assert not np.any(lab[:, : vil.train_cols] == village.MUD)  # training area has no mud
    assert np.any(lab == village.MUD) and np.any(lab == village.OBSTACLE)
    assert 3 <= len(scen.demos) <= 5 and [t.name for t in scen.tests] == ["T1", "T2", "T3"]
    states = np.concatenate([d.cells for d in scen.demos])
    assert np.all(states[:, 1] < vil.train_cols)
    assert np.mean(lab[states[:, 0], states[:, 1]] == village.ASPHALT) > 0.9
    for t in scen.tests:
        assert lab[t.start] == village.ASPHALT and lab[t.goal] == village.ASPHALT
        line = line_cells(t.start, t.goal)
        assert sum(lab[r, c] == village.MUD for r, c in line) >= 3  # short route crosses mud
    tm = vil.training_mdp()
    assert tm.shape == (lab.shape[0], vil.train_cols)
    for i, d in enumerate(scen.demos):
        tm.validate(d, i)


def test_noisy_maps():
    vil = village.generate(0, small=True)
    pas = vil.scenario.mdp.passable_np
    m = village.noisy_mdp(vil, np.random.default_rng(1), relabel=0.03, blur=0.0)
    changed = np.argmax(m.features_np, -1)[pas] != vil.labels[pas]
    assert 0.01 < changed.mean() < 0.05
    np.testing.assert_array_equal(m.passable_np, pas)
    b = village.noisy_mdp(vil, np.random.default_rng(1), relabel=0.03, blur=0.7)
    np.testing.assert_allclose(b.features_np[pas].sum(-1), 1.0)
    frac = (b.features_np[pas] > 0.01) & (b.features_np[pas] < 0.99)
    assert frac.any()  # blurred boundaries
    with pytest.raises(ValueError, match="relabel"):
        village.noisy_mdp(vil, np.random.default_rng(1), relabel=2.0)


def _experiment():
    from rabrl_jax.experiments import village as village_experiment

    return village_experiment


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("village")
    return _experiment().run(out, small=True, seed=0, progress=False)


def test_claim_on_small_village(small_run):
    fits = small_run["fits"]
    g, a, m = 0, 1, 2
    uni = fits["rabrl-uniform"]
    # mud has the highest entropy and RABRL puts it at the bottom
    assert np.argmax(uni["entropy"]) == m and uni["entropy"][m] > 0.99
    assert np.argmax(fits["rabrl-dirichlet"]["entropy"]) == m
    assert uni["weights"][m] == -2.0 and uni["weights"][m] <= uni["weights"].min()
    assert uni["weights"][a] > uni["weights"][g]
    # the baseline leaves mud at 0 and so ranks it above grass
    base = fits["maxent"]["weights"]
    assert base[m] == 0.0 and base[m] > base[g] and base[a] > base[g]
    mr = small_run["summary"]["mean_risk"]
    for t in ("T1", "T2", "T3"):
        assert mr[t, "rabrl-uniform"] < mr[t, "maxent"]
        assert mr[t, "rabrl-uniform"] == 0.0
        assert mr[t, "rabrl-dirichlet"] <= mr[t, "maxent"]


def test_outputs_written(small_run):
    out = small_run["out_dir"]
    for name in (
        "results.md",
        "entropy.csv",
        "weights.csv",
        "risk.csv",
        "length.csv",
        "pvalues.csv",
        "runs.csv",
        "marginals.png",
        "costmaps.png",
        "risk_vs_length.png",
    ):
        assert (out / name).is_file(), name
    md = (out / "results.md").read_text()
    assert "Marginal entropies" in md and "Welch" in md
    assert len(small_run["runs"]) == 3 * 3  # 3 scenarios x 3 models x 1 run
