"""The ``examples/yard`` scenario folder loads, fits and plans as ``examples/README.md`` says."""

import re
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import reference as ref

import rabrl_jax as rj
from rabrl_jax import cli

YARD = Path(__file__).resolve().parent.parent / "examples" / "yard"
README = YARD.parent / "README.md"


@pytest.fixture(scope="module")
def yard():
    return rj.load_scenario(YARD, dtype=jnp.float64)


@pytest.fixture(scope="module")
def posterior(yard):
    space = rj.RewardSpace([-2, -1, 0, 1], yard.mdp.num_features)
    return rj.discrete_posterior(
        yard.mdp, yard.demos, space, beta=0.3, prior=rj.priors.modified_uniform()
    )


def test_files_map_to_cells_as_documented(yard):
    m = yard.mdp
    assert (
        m.shape == (16, 24)
        and m.resolution == 0.5
        and yard.terrains
        == (
            "grass",
            "gravel",
            "mud",
        )
    )
    # PNG row 0 is the top (north): the wall stub on the south edge is grid row 0
    assert not m.passable_np[0, 10:14].any() and m.passable_np[15, 10:14].all()
    gravel = m.features_np[..., 1] > 0.5
    assert gravel[2:4, 0:20].all() and gravel[14:16, 0:20].all()
    # the pose track (x, y) in metres: col = floor(x / 0.5), row = floor(y / 0.5);
    # 9.75 m, 7.75 m -> (15, 19), and the goal is the last cell
    west = yard.demos[2]
    assert west.start == (15, 19) and west.goal == (15, 0)
    assert np.all(np.abs(np.diff(west.cells, axis=0)).max(axis=1) == 1)
    assert yard.demos[0].goal == (14, 18) and yard.demos[1].goal == (3, 17)
    assert yard.dangerous == "mud" and [t.name for t in yard.tests] == ["across", "corner"]


def test_fit_matches_the_reference_and_the_readme(yard, posterior):
    m = yard.mdp
    space = posterior.space
    c = posterior.step_cost
    phi, pas = m.features_np, m.passable_np
    # an independent float64 loop (tests/reference.py): the pose-track demonstration's
    # log-likelihood under the most probable weight vector
    k = int(np.argmax(posterior.log_prob))
    cells = yard.demos[2].cells.tolist()
    want = ref.demo_log_likelihood(phi, pas, space.weights[k], 0.3, c, cells)
    assert posterior.demo_log_likelihood[k, 2] == pytest.approx(want, rel=1e-7)
    # the table of the README: gravel certain and best, grass worst, mud bad and fairly sure
    w = posterior.risk_averse_weights(0.01)
    ent = posterior.entropy()
    text = README.read_text()
    for name, i in (("grass", 0), ("gravel", 1), ("mud", 2)):
        row = re.search(rf"^{name}\s+(.+)$", text, re.M).group(1).split()
        np.testing.assert_allclose(
            [float(v) for v in row], [*posterior.marginals()[i], ent[i], w[i]], atol=1.5e-3
        )
    assert w[1] == pytest.approx(1.0, abs=1e-4) and w[0] < w[2] < 0.0
    assert posterior.risk_averse_weights(0.9)[2] == -2.0  # "try --epsilon 0.9"


def test_readme_python_and_plan(yard, posterior):
    w = posterior.risk_averse_weights(0.01)
    cost = rj.costmap(yard.mdp, w, reference=max(posterior.space.values))
    path = rj.plan(cost, (9, 19), (9, 0))
    assert tuple(path[0]) == (9, 19) and tuple(path[-1]) == (9, 0)
    assert len(path) == 26
    assert rj.risk(path, yard.mdp.features_np, 2) == 0.0  # round the mud on gravel
    assert rj.path_length(path, 0.5) == pytest.approx(13.33, abs=0.01)
    straight = np.array([(9, c) for c in range(19, -1, -1)])
    assert rj.risk(straight, yard.mdp.features_np, 2) > 0.3  # the line it avoided


def test_cli_fit_then_plan(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["fit", str(YARD)]) == 0
    assert (tmp_path / "fit-yard" / "costmap.yaml").is_file()
    assert cli.main(["plan", str(YARD), "--start", "9,19", "--goal", "9,0"]) == 0
    out = capsys.readouterr().out
    assert "26 cells from (9, 19) to (9, 0), 13.33 m" in out and "risk (mud) 0.000" in out
