"""rabrl: every check before the work, no silent wrong result, the commands' shared house."""

import ast
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from cli_checks import one_error_line, write_tiny_scenario

import rabrl_jax as rj
from rabrl_jax import cli
from rabrl_jax.cli.args import figure_path
from rabrl_jax.scenarios import Scenario, TestCase, save_scenario

ROOT = Path(__file__).resolve().parents[1]
YARD = ROOT / "examples" / "yard"
UNWRITABLE = Path("/sys/rabrl-test-out")  # refused even to root (sysfs)
needs_sysfs = pytest.mark.skipif(not Path("/sys/kernel").is_dir(), reason="needs Linux sysfs")


@pytest.fixture(scope="module")
def scen_dir(tmp_path_factory):
    """The 7 x 10 scenario of test_cli_plan (same shapes: XLA compiles once)."""
    return write_tiny_scenario(tmp_path_factory.mktemp("scen"))


@pytest.fixture
def no_work(monkeypatch):
    """Any posterior, sweep or estimate started fails the test: the checks come first."""

    def work(*args, **kwargs):
        raise AssertionError("work started before the inputs were checked")

    import rabrl_jax.engine.sweep as sweep_pkg

    for target, name in [
        (rj, "discrete_posterior"),
        (rj, "estimate_sweep"),
        (rj, "sweep"),
        (sweep_pkg, "sweep"),
        (sweep_pkg, "estimate_sweep"),
    ]:
        monkeypatch.setattr(target, name, work)


def _pose_file(tmp_path, text, name="p.csv"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@needs_sysfs
@pytest.mark.parametrize(
    "argv",
    [
        ["fit", str(YARD), "--out", str(UNWRITABLE)],
        ["query", str(YARD), "--figure", str(UNWRITABLE / "q.png")],
        ["sweep", str(YARD), "--betas", "0.3", "--epsilons", "0", "--out", str(UNWRITABLE)],
        ["sweep", str(YARD), "--betas", "0.3", "--epsilons", "0", "--store", str(UNWRITABLE)],
        ["plan", str(YARD), "--start", "9,19", "--goal", "9,0", "--out", str(UNWRITABLE) + ".csv"],
    ],
)
def test_unwritable_outputs_are_refused_before_any_work(argv, no_work, capsys):
    assert cli.main(argv) == 2
    err = one_error_line(capsys, argv[0])
    assert "not writable" in err or "cannot write" in err, err


def test_every_check_before_the_work(no_work, tmp_path, capsys):
    yard = str(YARD)
    cases = [
        # a CVaR goal on an obstacle: refused before the posterior is fitted
        (["plan", yard, "--start", "9,19", "--goal", "5,14", "--risk", "cvar"], "impassable"),
        (["plan", yard, "--start", "9,19", "--goal", "9,0", "--figure", "plan.txt"], ".png"),
        (
            ["check", yard, "--path", _pose_file(tmp_path, "x,y\n1,1\nnan,2\n", "a.csv")],
            "line 3: NaN",
        ),
        (["check", yard, "--path", _pose_file(tmp_path, "x,y\n1,1\n1,99\n", "b.csv")], "b.csv"),
        (
            ["check", yard, "--path", _pose_file(tmp_path, "row,col\n0,0\n0,99\n", "c.csv")],
            "c.csv: line 3",
        ),
        (["query", yard, "--figure", "q.txt"], ".png"),
        (["fit", yard, "--values", "1,1"], "distinct"),
        (["sweep", yard, "--betas", "0.3,0.3", "--epsilons", "0"], "repeated value(s) 0.3"),
    ]
    for argv, words in cases:
        assert cli.main(argv) == 2, argv
        err = one_error_line(capsys, argv[0])
        assert words in err, (argv, err)


def test_unreachable_test_is_named_before_any_work(no_work, tmp_path, capsys):
    """A test whose goal is walled off: the scenario is refused at load, naming the test."""
    lab = np.zeros((6, 6), int)
    pas = np.ones(lab.shape, bool)
    pas[:, 3] = False  # a wall from top to bottom
    mdp = rj.GridMDP(np.eye(2)[lab], pas)
    scen = Scenario(
        "walled",
        ("grass", "mud"),
        mdp,
        (rj.Demonstration([(0, 0), (0, 1), (0, 2)]),),
        (TestCase("ok", (0, 0), (5, 2)), TestCase("far", (0, 0), (5, 5))),
        None,
    )
    save_scenario(scen, tmp_path / "w")
    argv = ["sweep", str(tmp_path / "w"), "--betas", "0.3", "--epsilons", "0"]
    assert cli.main(argv) == 2
    err = one_error_line(capsys, "sweep")
    assert "tests[1] (far)" in err and "cannot be reached" in err


def test_figure_path_names_the_file_written(tmp_path):
    (tmp_path / "figs").mkdir()
    assert figure_path(tmp_path / "figs", "plan.png") == tmp_path / "figs" / "plan.png"
    assert figure_path(tmp_path / "noext", "plan.png") == tmp_path / "noext.png"
    assert figure_path(f"{tmp_path}/new/", "q.png") == tmp_path / "new" / "q.png"
    assert figure_path(tmp_path / "a.PNG", "plan.png") == tmp_path / "a.PNG"
    for bad in ["plan.txt", "plan.pdf"]:
        with pytest.raises(ValueError, match="PNG"):
            figure_path(tmp_path / bad, "plan.png")


def test_grids_of_betas_are_sorted_and_distinct(capsys):
    from rabrl_jax.cli.commands.sweep import _grid

    np.testing.assert_array_equal(_grid("1,0.5,0.1", "--betas"), [0.1, 0.5, 1.0])
    assert "--betas sorted ascending" in capsys.readouterr().out
    np.testing.assert_array_equal(_grid("1:0:3", "--betas"), [0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="repeated"):
        _grid("0.1,0.5,0.1", "--betas")


def test_fit_table_columns_never_run_together(capsys):
    from rabrl_jax.cli.commands.fit import _print_table

    values = np.array([-2.0, -1.0, 0.0, 1e6])
    marg = np.full((2, 4), 0.25)
    _print_table(["grass", "a-long-terrain-name"], values, marg, [0.5, 1.0], [1e6, -2.0])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split() == [
        "feature",
        "P(-2)",
        "P(-1)",
        "P(0)",
        "P(1e+06)",
        "entropy",
        "weight",
    ]
    for line in lines[1:]:
        assert len(line.split()) == 7, line
        assert float(line.split()[-1]) in (1e6, -2.0)


def test_commands_do_not_import_each_other_and_none_is_skipped(monkeypatch):
    for f in (ROOT / "rabrl_jax" / "cli" / "commands").glob("*.py"):
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert node.level == 0, f"{f.name} imports .{node.module}"
                assert not (node.module or "").startswith("rabrl_jax.cli.commands"), f.name
            if isinstance(node, ast.Import):
                assert not any(a.name.startswith("rabrl_jax.cli.commands") for a in node.names)
    monkeypatch.setattr(cli, "COMMANDS", (*cli.COMMANDS, "no_such_command"))
    with pytest.raises(ModuleNotFoundError, match="no_such_command"):
        cli.build_parser()


def test_scenario_and_model_options_are_one_group():
    """--beta / --values / --prior mean the same and default the same in every command."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")  # noqa: SLF001 - test only
    for name in ["fit", "check", "query", "ask", "sweep", "example", "plan"]:
        p = sub.choices[name]
        group = next(g for g in p._action_groups if g.title == "scenario and model")  # noqa: SLF001
        dests = {a.dest for a in group._group_actions}  # noqa: SLF001
        assert {"values", "prior"} <= dests, name
        if name != "sweep":
            assert "beta" in dests, name
        defaults = {a.dest: a.default for a in group._group_actions}  # noqa: SLF001
        if name != "plan":  # plan: None until --risk cvar
            assert defaults["values"] == "-2,-1,0,1" and defaults["prior"] == "modified-uniform"


def test_show_lists_the_test_cells(capsys):
    assert cli.main(["show", str(YARD)]) == 0
    out = capsys.readouterr().out
    assert "across  --start 9,19 --goal 9,0" in out and "corner  --start 2,0 --goal 15,19" in out
    assert "no terrain" not in out and "on no cell" not in out


def test_cells_and_terrains_without_evidence_are_named(tmp_path, capsys):
    """A terrain image left black (mud on no cell) made its cells featureless: the costmap
    wrote them unknown (255) and nothing said so; 'show' names the terrain and counts the
    cells, 'fit' counts them."""
    import shutil

    from PIL import Image

    shutil.copytree(YARD, tmp_path / "yard")
    Image.fromarray(np.zeros((16, 24), np.uint8)).save(tmp_path / "yard" / "mud.png")
    assert cli.main(["show", str(tmp_path / "yard")]) == 0
    out = capsys.readouterr().out
    n = int(round(0.09 * (16 * 24 - 11)))  # mud's share of the passable cells, as shown
    assert "terrains on no cell (every value 0; check their images): mud" in out
    bare = int(out.split("passable cells with no terrain (every feature 0): ")[1].split(";")[0])
    assert abs(bare - n) <= 2
    argv = ["fit", str(tmp_path / "yard"), "--out", str(tmp_path / "f"), "--no-progress"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert f"{bare} passable cell(s) have no terrain" in out
    assert yaml.safe_load((tmp_path / "f" / "weights.yaml").read_text())["unknown_cells"] == bare


def test_fit_float64(scen_dir, tmp_path, capsys):
    """--float64: the same weights as float32 (this map is well inside float32's range),
    recorded in weights.yaml."""
    got = {}
    for flag in ([], ["--float64"]):
        out = tmp_path / ("f64" if flag else "f32")
        assert cli.main(["fit", str(scen_dir), "--out", str(out), "--no-progress", *flag]) == 0
        meta = yaml.safe_load((out / "weights.yaml").read_text())
        got[meta["dtype"]] = meta
    assert "float64" in capsys.readouterr().out
    assert set(got) == {"float32", "float64"}
    np.testing.assert_allclose(got["float64"]["entropy"], got["float32"]["entropy"], atol=1e-4)
    np.testing.assert_allclose(got["float64"]["weights"], got["float32"]["weights"], rtol=1e-5)


def test_query_says_what_it_clamps_and_its_noise(scen_dir, tmp_path, capsys):
    (tmp_path / "figs").mkdir()
    argv = ["query", str(scen_dir), "--top", "100000", "--samples", "4", "--points", "2"]
    argv += ["--epsilon", "0.2", "--figure", str(tmp_path / "figs"), "--no-progress"]
    assert cli.main(argv) == 0
    out = capsys.readouterr().out
    assert "--top 100000: only" in out
    assert "±" in out and "standard error" in out
    drawn = tmp_path / "figs" / "query-tiny.png"
    assert f"wrote {drawn}" in out and drawn.is_file()
    ranks = [ln for ln in out.splitlines() if ln.strip()[:1].isdigit()]
    gains = [float(ln.split()[4].lstrip("~").split("±")[0]) for ln in ranks]
    assert all(math.isfinite(g) for g in gains)


@pytest.mark.parametrize("argv", [["fit"], ["fitt"], ["plan", "x", "--start", "1,1"]])
def test_usage_errors_are_one_line(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ": error: " in err[0] and "--help" in err[0], err


def test_plan_figure_draws_unknown_cells_grey(tmp_path):
    """Unknown cells are light grey, as the legend says, whatever cost they carry."""
    from PIL import Image

    from rabrl_jax.cli.commands.plan import draw_plan

    mdp = rj.GridMDP(np.eye(2)[np.zeros((6, 8), int)])
    cost = np.linspace(1.0, 4.0, 48).reshape(6, 8)
    unknown = np.zeros((6, 8), bool)
    unknown[2:4, 5:8] = True  # cells at the top cost
    grey = np.array([191, 191, 191])
    counts = []
    for mask in (None, unknown):
        f = draw_plan(tmp_path / "p.png", mdp, cost, [], title="t", cbar_label="c", unknown=mask)
        with Image.open(f) as im:
            rgb = np.asarray(im.convert("RGB")).reshape(-1, 3)
        counts.append(int(np.all(np.abs(rgb.astype(int) - grey) <= 1, axis=1).sum()))
    # six of 48 cells: thousands of grey pixels (a few from anti-aliased text without them)
    assert counts[0] < 500 < 3000 < counts[1], counts
