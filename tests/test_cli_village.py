"""The demo / fit / plan subcommands: exit codes and one-line errors."""

import numpy as np
import pytest
import yaml
from cli_checks import one_error_line

import rabrl_jax as rj
from rabrl_jax import cli
from rabrl_jax.scenarios import Scenario, TestCase, save_scenario


@pytest.fixture(scope="module")
def scen_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("scen")
    lab = np.zeros((6, 9), int)
    lab[1, :] = 1
    lab[1:, 8] = 1
    lab[3:5, 3:6] = 2
    pas = np.ones(lab.shape, bool)
    pas[5, 0] = False
    mdp = rj.GridMDP(np.eye(3)[lab], pas, resolution=0.5)
    demos = (rj.Demonstration([(1, c) for c in range(0, 8)] + [(2, 8), (3, 8)]),)
    scen = Scenario(
        "tiny", ("grass", "asphalt", "mud"), mdp, demos, (TestCase("T1", (4, 0), (4, 8)),), "mud"
    )
    save_scenario(scen, d)
    return d


def test_fit_then_plan(scen_dir, tmp_path, capsys):
    out = tmp_path / "fit"
    rc = cli.main(["fit", str(scen_dir), "--out", str(out), "--values", "-2,-1,0,1"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "entropy" in text and "mud" in text and "asphalt" in text
    meta = yaml.safe_load((out / "weights.yaml").read_text())
    assert meta["terrains"] == ["grass", "asphalt", "mud"] and len(meta["weights"]) == 3
    assert (out / "costmap.yaml").is_file() and (out / "costmap.pgm").is_file()
    # the risk layers beside it, at --alpha's default 0.1, in the nav2 raw encoding
    assert meta["cvar_alpha"] == 0.1 and "costmap_uncertainty.yaml" in text
    mdp = rj.load_scenario(str(scen_dir)).mdp
    for name in ("costmap_cvar", "costmap_uncertainty"):
        layer = rj.load_costmap(out / f"{name}.yaml")
        assert layer.shape == mdp.shape and layer.passable.tolist() == mdp.passable_np.tolist()
    unc = rj.load_costmap(out / "costmap_uncertainty.yaml").cost
    assert unc[3, 4] > 0.9 and unc[1, 2] < unc[3, 4]  # mud never demonstrated, asphalt was
    assert cli.main(["fit", str(scen_dir), "--out", str(out), "--alpha", "1.5"]) == 2
    assert "--alpha must be in (0, 1]" in one_error_line(capsys, "fit")
    path_csv = tmp_path / "path.csv"
    rc = cli.main(
        [
            "plan",
            str(scen_dir),
            "--start",
            "4,0",
            "--goal",
            "4,8",
            "--costmap",
            str(out / "costmap.yaml"),
            "--out",
            str(path_csv),
        ]
    )
    assert rc == 0
    text = capsys.readouterr().out
    assert "m, cost" in text and "risk (mud)" in text
    cells = np.loadtxt(path_csv, delimiter=",", skiprows=1)
    assert cells[0].tolist() == [4, 0] and cells[-1].tolist() == [4, 8]
    # planning errors: obstacle, off the map
    assert (
        cli.main(
            [
                "plan",
                str(scen_dir),
                "--start",
                "5,0",
                "--goal",
                "4,8",
                "--costmap",
                str(out / "costmap.yaml"),
            ]
        )
        == 2
    )
    assert "obstacle" in one_error_line(capsys, "plan")
    assert (
        cli.main(
            [
                "plan",
                str(scen_dir),
                "--start",
                "4,0",
                "--goal",
                "4,80",
                "--costmap",
                str(out / "costmap.yaml"),
            ]
        )
        == 2
    )
    assert "off the" in one_error_line(capsys, "plan")


def test_user_errors(scen_dir, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert cli.main(["fit", str(tmp_path / "missing")]) == 2
    assert "scenario not found" in one_error_line(capsys, "fit")
    assert cli.main(["fit", str(scen_dir), "--epsilon", "2"]) == 2
    assert "--epsilon" in one_error_line(capsys, "fit")
    assert cli.main(["fit", str(scen_dir), "--values", "1"]) == 2
    assert "--values" in one_error_line(capsys, "fit")
    assert cli.main(["plan", str(scen_dir), "--start", "1,x", "--goal", "4,8"]) == 2
    assert "bad --start" in one_error_line(capsys, "plan")
    assert cli.main(["plan", str(scen_dir), "--start", "4,0", "--goal", "4,8"]) == 2
    assert "costmap not found" in one_error_line(capsys, "plan")


@pytest.mark.parametrize("command", ["demo", "fit", "plan"])
def test_help(command, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main([command, "--help"])
    assert e.value.code == 0
    assert command in capsys.readouterr().out


@pytest.mark.slow
def test_fit_mcmc(scen_dir, tmp_path, capsys):
    rc = cli.main(
        [
            "fit",
            str(scen_dir),
            "--mcmc",
            "--num-samples",
            "50",
            "--num-warmup",
            "50",
            "--out",
            str(tmp_path / "m"),
        ]
    )
    assert rc in (0, 2)
    if rc == 0:
        assert (tmp_path / "m" / "costmap.yaml").is_file()
        # the samples binned on W: the demonstrated asphalt is surer than the unseen mud
        unc = rj.load_costmap(tmp_path / "m" / "costmap_uncertainty.yaml").cost
        assert unc[1, 2] < unc[3, 4]
    else:
        assert "mcmc" in one_error_line(capsys, "fit")


@pytest.mark.slow
def test_demo_small(tmp_path, capsys):
    assert cli.main(["demo", "--small", "--out", str(tmp_path / "d"), "--no-progress"]) == 0
    assert "Mean risk" in capsys.readouterr().out
