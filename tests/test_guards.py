"""No confident wrong answers: the guards of the exact posterior and the CLI.

Each test feeds an input that used to give a plausible-looking but wrong result and checks the
``ValueError`` (API) or the one-line error with exit status 2 (``rabrl``)."""

import shutil
import warnings

import numpy as np
import pytest

import rabrl_jax as rj
from rabrl_jax import cli
from rabrl_jax.engine import guards
from rabrl_jax.engine.budget import format_duration


@pytest.fixture(scope="module")
def small():
    return rj.load_scenario("village-small")


def _post(scen, **kw):
    args = dict(beta=0.3, prior=rj.priors.modified_uniform())
    args.update(kw)
    mdp = kw.pop("mdp", scen.mdp)
    args.pop("mdp", None)
    return rj.discrete_posterior(
        mdp, list(scen.demos), rj.RewardSpace([-2, -1, 0, 1], mdp.num_features), **args
    )


def _cli(argv, capsys):
    rc = cli.main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_step_cost_below_the_bound_is_refused(small):
    # beta * max(W) + log 8 = 0.3 + 2.079 = 2.379; the default adds 0.5
    with pytest.raises(ValueError) as e:
        _post(small, step_cost=0.0)
    msg = str(e.value)
    assert "below the convergence bound" in msg and "2.379" in msg
    assert "64 of the 64 weight vectors" in msg and "w = [1, 1, 1]" in msg
    assert "default step cost is 2.879" in msg
    with pytest.raises(ValueError, match="37 of the 64 weight vectors break it"):
        _post(small, step_cost=2.3)  # the 64 - 27 vectors with a weight 1: 0.3 + log 8 > 2.3


@pytest.mark.slow  # ~20 s: two whole posteriors (the refusals above run no solve)
def test_step_cost_at_the_bound_or_discounted_is_not_refused(small):
    _post(small, step_cost=2.879)  # the default passes
    # a discounted model converges for any step cost: no refusal
    _post(small, step_cost=0.5, options=rj.SolverOptions(discount=0.9))


def test_estimate_refuses_what_the_run_refuses(small):
    # the estimate runs the same step-cost guard, so the CLI can say what it will fit only
    # after the inputs pass
    space = rj.RewardSpace([-2, -1, 0, 1], 3)
    demos = list(small.demos)
    with pytest.raises(ValueError, match="below the convergence bound"):
        rj.estimate_sweep(small.mdp, demos, space, betas=[0.3], step_cost=0.0)
    assert rj.estimate_sweep(small.mdp, demos, space, betas=[0.3]).seconds >= 0


def test_sweep_refuses_a_step_cost_below_the_bound(small):
    # the sweep takes the same guard as the posterior, before any solve (largest beta 1.0:
    # bound 1.0 * max(W) + log 8 = 3.079)
    with pytest.raises(
        ValueError, match=r"below the convergence bound.* = 3\.079.*default step cost is 3\.579"
    ):
        rj.sweep(
            small.mdp,
            list(small.demos),
            rj.RewardSpace([-2, -1, 0, 1], 3),
            betas=[0.3, 1.0],
            epsilons=[0.0],
            prior=rj.priors.modified_uniform(),
            step_cost=2.9,
        )


def test_cli_step_cost_zero_exits_2_with_one_line(small, tmp_path, capsys):
    rc, out, err = _cli(
        ["fit", "village-small", "--step-cost", "0", "--out", str(tmp_path)], capsys
    )
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("rabrl fit: error: step_cost 0 is below")
    assert not (tmp_path / "costmap.yaml").exists()


@pytest.mark.filterwarnings("ignore:soft value iteration did not converge")
def test_huge_features_are_refused(small):
    labels = np.argmax(small.mdp.features_np, -1)
    huge = rj.GridMDP(np.eye(3)[labels] * 1e30, small.mdp.passable_np)
    with pytest.raises(ValueError, match=r"features up to 1e\+30.*scale the features"):
        _post(small, mdp=huge)


@pytest.mark.slow  # ~18 s: solves that run to their cap
def test_huge_features_without_the_checks_are_never_silent(small, monkeypatch):
    labels = np.argmax(small.mdp.features_np, -1)
    huge = rj.GridMDP(np.eye(3)[labels] * 1e30, small.mdp.passable_np)
    # without the up-front checks (scale; the step cost equals its bound after rounding) the
    # answer is never silent: the solves that cannot converge are reported (the normalisation
    # check is tested by hand below)
    monkeypatch.setattr(guards, "MAX_REWARD_SCALE", np.inf)
    monkeypatch.setattr(guards, "check_step_cost", lambda *a: None)
    with warnings.catch_warnings(record=True) as rec:
        warnings.simplefilter("always")
        try:
            _post(small, mdp=huge)
            raised = False
        except ValueError as e:
            raised = "normalised" in str(e) or "likelihood 0" in str(e)
    assert raised or any("did not converge" in str(r.message) for r in rec)


def test_check_normalised_by_hand():
    ok = np.log(np.full((1, 4), 0.25))
    guards.check_normalised(ok, np.full((1, 4), -3.0), np.array([1.0]))
    tie = np.zeros((1, 4))  # four entries of probability 1
    with pytest.raises(ValueError, match="sums to 4"):
        guards.check_normalised(tie, np.full((1, 4), -1e25), np.array([1.0]))
    with pytest.raises(ValueError, match="cannot be normalised"):
        guards.check_normalised(ok, np.array([[-1.0, 2.0, -1.0, -1.0]]), np.array([1.0]))


def test_reward_space_that_takes_days_is_refused():
    rng = np.random.default_rng(0)
    mdp = rj.GridMDP(np.eye(8)[rng.integers(0, 8, (128, 128))])
    demo = rj.Demonstration([(0, i) for i in range(20)])
    space = rj.RewardSpace(np.linspace(-2, 1, 9), 8)
    with pytest.raises(ValueError) as e:
        rj.discrete_posterior(mdp, [demo], space, beta=0.3, prior=rj.priors.uniform())
    msg = str(e.value)
    assert "reward space too large" in msg and "43046721 weight vectors" in msg
    assert "days" in msg and "would fit (9 values ^ 5 features)" in msg
    assert "raise max_seconds" in msg
    # raising the limit lets it through the guard (not run here)
    est = rj.estimate_sweep(mdp, [demo], space, betas=[0.3], max_seconds=None)
    assert est.seconds > 86400


def test_format_duration():
    assert format_duration(30) == "30 s"
    assert format_duration(600) == "10 min"
    assert format_duration(5 * 3600) == "5.0 h"
    assert format_duration(13.6 * 86400) == "13.6 days"


def test_every_third_party_import_is_declared():
    """Each top-level module imported by the packages is a declared dependency (Pillow was
    imported as PIL but not declared)."""
    import ast
    import sys
    from pathlib import Path

    tomllib = pytest.importorskip("tomllib")  # Python 3.11+

    root = Path(__file__).resolve().parents[1]
    deps = tomllib.loads((root / "pyproject.toml").read_text())["project"]["dependencies"]
    declared = {d.split(">")[0].split("=")[0].split("<")[0].strip().lower() for d in deps}
    dist = {"PIL": "pillow", "cv2": "opencv-python-headless", "skimage": "scikit-image"}
    dist.update({"yaml": "pyyaml"})
    ours = {"rabrl_jax", "perception"}
    found = {}
    for pkg in ours:
        for f in (root / pkg).rglob("*.py"):
            for node in ast.walk(ast.parse(f.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                for n in names:
                    top = n.split(".")[0]
                    if top not in ours and top not in sys.stdlib_module_names:
                        found.setdefault(top, f.relative_to(root))
    missing = {m: str(f) for m, f in found.items() if dist.get(m, m).lower() not in declared}
    assert not missing, f"imported but not declared in pyproject.toml: {missing}"


@pytest.fixture(scope="module")
def village_fit(tmp_path_factory):
    """``rabrl fit`` of a saved copy of village-small at beta 1 and epsilon 0: ``(scenario
    folder, scenario file, fit folder, exit status)``, one fit for the two tests below."""
    from rabrl_jax.scenarios import save_scenario

    root = tmp_path_factory.mktemp("village_fit")
    path = save_scenario(rj.load_scenario("village-small"), root / "s")
    out = root / "fit"
    rc = cli.main(["fit", str(root / "s"), "--beta", "1.0", "--epsilon", "0", "--out", str(out)])
    return root / "s", path, out, rc


def test_cli_epsilon_zero_flags_the_uniform_marginal(village_fit):
    import yaml

    _, _, out, rc = village_fit
    assert rc == 0
    meta = yaml.safe_load((out / "weights.yaml").read_text())
    mud = meta["terrains"].index("mud")
    assert meta["weights"][mud] == -2.0 and meta["entropy"][mud] == pytest.approx(1.0)


def test_cli_bad_files_exit_2_with_one_line(village_fit, tmp_path, capsys):
    import yaml

    folder, saved, fitted, rc = village_fit
    assert rc == 0  # the saved scenario and its fit
    shutil.copytree(folder, tmp_path / "s")
    path = tmp_path / "s" / saved.name
    path.write_text(path.read_text().replace("dangerous:", "dangerus:"))
    rc, _, err = _cli(["fit", str(tmp_path / "s"), "--out", str(tmp_path / "o")], capsys)
    assert rc == 2 and err.count("\n") == 1
    assert "unknown field 'dangerus' (did you mean 'dangerous'?" in err
    path.write_text(path.read_text().replace("dangerus:", "dangerous:"))
    assert path.read_text() == saved.read_text()  # the file the fixture fitted (exit 0)
    cm = tmp_path / "fit"
    shutil.copytree(fitted, cm)
    ypath = cm / "costmap.yaml"
    meta = yaml.safe_load(ypath.read_text())
    meta["origin"] = [0.0, 0.0, 0.3]
    ypath.write_text(yaml.safe_dump(meta))
    rc, _, err = _cli(
        ["plan", str(tmp_path / "s"), "--costmap", str(ypath), "--start", "3,3", "--goal", "4,4"],
        capsys,
    )
    assert rc == 2 and err.count("\n") == 1 and "origin yaw 0.3 is not supported" in err
