"""rabrl plan --risk cvar / --figure, rabrl check, rabrl query: outputs, files, one-line errors."""

import csv

import numpy as np
import pytest
from cli_checks import one_error_line, write_tiny_scenario
from PIL import Image

import rabrl_jax as rj
from rabrl_jax import cli


@pytest.fixture(scope="module")
def scen_dir(tmp_path_factory):
    """7 x 10: asphalt rows 1-2, a mud block rows 3-6 cols 3-6, grass elsewhere; one
    demonstration along row 1, one from (3, 0) to (3, 9) that takes the road around the mud."""
    return write_tiny_scenario(tmp_path_factory.mktemp("scen"))


def read_cells(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["row", "col"]
    return np.array(rows[1:], int)


def test_plan_cvar_with_figure_then_check(scen_dir, tmp_path, capsys):
    out, fig = tmp_path / "p.csv", tmp_path / "p.png"
    argv = ["plan", str(scen_dir), "--start", "3,0", "--goal", "3,9", "--risk", "cvar"]
    rc = cli.main(argv + ["--alpha", "0.1", "--out", str(out), "--figure", str(fig)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "cvar, alpha=0.1" in text and "CVaR" in text and "LP bound" in text
    cells = read_cells(out)
    assert tuple(cells[0]) == (3, 0) and tuple(cells[-1]) == (3, 9)
    with Image.open(fig) as im:
        assert im.size[0] > 400 and im.size[1] > 300
    # risk-averse: the plan goes around the unseen mud, and the monitor agrees
    lab = np.argmax(rj.load_scenario(str(scen_dir)).mdp.features_np, -1)
    assert not np.any(lab[cells[:, 0], cells[:, 1]] == 2)
    check = ["check", str(scen_dir), "--epsilon", "0.2"]  # mud's H is about 0.83, the rest less
    assert cli.main(check + ["--path", str(out), "--strict"]) == 0
    text = capsys.readouterr().out
    assert "verdict: OK" in text and "mud (H" in text
    # a straight path through the mud, as poses in metres: flagged, --strict exits 1
    xy = tmp_path / "xy.csv"
    with open(xy, "w") as fh:
        fh.write("x,y,yaw\n")
        for c in range(10):
            fh.write(f"{2.0 + (c + 0.5) * 0.5},{1.0 + 5.5 * 0.5},0.0\n")
    assert cli.main(check + ["--path", str(xy), "--strict"]) == 1
    text = capsys.readouterr().out
    assert "poses (x, y in metres)" in text and "flagged: 4 cells on mud: 3-6" in text
    assert "WARNING" in text


def test_plan_entropy_figure(scen_dir, tmp_path, capsys):
    fit = tmp_path / "fit"
    assert cli.main(["fit", str(scen_dir), "--out", str(fit)]) == 0
    fig = tmp_path / "e.png"
    argv = ["plan", str(scen_dir), "--start", "5,0", "--goal", "5,9"]
    rc = cli.main(argv + ["--costmap", str(fit / "costmap.yaml"), "--figure", str(fig)])
    assert rc == 0
    assert "wrote" in capsys.readouterr().out
    with Image.open(fig) as im:
        assert im.size[0] > 400


def test_query_prints_a_ranking_and_draws_it(scen_dir, tmp_path, capsys):
    fig = tmp_path / "q.png"
    argv = ["query", str(scen_dir), "--top", "2", "--samples", "4", "--points", "2"]
    argv += ["--epsilon", "0.2"]
    assert cli.main(argv + ["--figure", str(fig)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "score = expected entropy drop of mud" in lines[0]
    assert lines[1].split()[:3] == ["rank", "start", "goal"]
    assert lines[2].split()[0] == "1" and lines[3].split()[0] == "2"
    assert float(lines[2].split()[3]) >= float(lines[3].split()[3])
    assert fig.is_file()


def test_user_errors_are_one_line(scen_dir, tmp_path, capsys):
    base = ["plan", str(scen_dir), "--start", "5,0", "--goal", "5,9", "--risk", "cvar"]
    assert cli.main(base + ["--alpha", "0"]) == 2
    assert "alpha" in one_error_line(capsys, "plan")
    assert cli.main(base[:3] + ["0,0"] + base[4:]) == 2
    assert "obstacle" in one_error_line(capsys, "plan")
    assert cli.main(["check", str(scen_dir), "--path", str(tmp_path / "none.csv")]) == 2
    assert "not found" in one_error_line(capsys, "check")
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    assert cli.main(["check", str(scen_dir), "--path", str(bad)]) == 2
    assert "header" in one_error_line(capsys, "check")
    jump = tmp_path / "jump.csv"
    jump.write_text("row,col\n5,0\n5,4\n")
    assert cli.main(["check", str(scen_dir), "--path", str(jump)]) == 2
    assert "not a move" in one_error_line(capsys, "check")
    assert cli.main(["query", str(scen_dir), "--top", "0"]) == 2
    assert "--top" in one_error_line(capsys, "query")


def test_plan_refuses_foreign_costmaps_and_cvar_options(scen_dir, tmp_path, capsys):
    """QA 2, 3, 7: a costmap of another resolution or origin is refused; cvar-only options
    without --risk cvar are refused naming them; negate in a raw map warns in one line."""
    import yaml

    fit = tmp_path / "fit"
    assert cli.main(["fit", str(scen_dir), "--out", str(fit), "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "(default for beta=0.3)" in text  # QA 4: the step cost and where it comes from
    assert f"{fit / 'costmap.pgm'}" in text and (fit / "costmap.pgm").is_file()  # QA 8
    meta = yaml.safe_load((fit / "costmap.yaml").read_text())
    argv = ["plan", str(scen_dir), "--start", "5,0", "--goal", "5,9", "--costmap"]
    for field, value, words in [
        ("resolution", 0.25, "resolution 0.25 m but the scenario map 0.5 m"),
        ("origin", [0.0, 1.0, 0.0], "origin (0, 1) but the scenario map (2, 1)"),
    ]:
        other = dict(meta, **{field: value})
        y = fit / f"other_{field}.yaml"
        y.write_text(yaml.safe_dump(other))
        assert cli.main(argv + [str(y)]) == 2
        assert words in one_error_line(capsys, "plan")
    good = argv + [str(fit / "costmap.yaml")]
    assert cli.main(good + ["--beta", "9", "--alpha", "0.5"]) == 2
    assert "--alpha, --beta only apply with --risk cvar" in one_error_line(capsys, "plan")
    assert cli.main(good + ["--values", "-1,0"]) == 2
    assert "--values only applies" in one_error_line(capsys, "plan")
    # the reverse: a costmap with the CVaR plan, which never read it
    assert cli.main(good + ["--risk", "cvar"]) == 2
    assert "--costmap only applies with --risk entropy" in one_error_line(capsys, "plan")
    negated = fit / "negated.yaml"
    negated.write_text(yaml.safe_dump(dict(meta, negate=1)))
    assert cli.main(argv + [str(negated)]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("rabrl plan: warning: ")
    assert "'negate' is ignored in raw mode" in err[0]


def test_outputs_never_replace_the_scenarios_files(scen_dir, tmp_path, capsys):
    """'rabrl plan yard --out yard/drive_west.csv' replaced a demonstration of the scenario it
    planned on, silently; outputs onto a scenario's own files are refused before any work."""
    import shutil

    import yaml

    d = tmp_path / "s"
    shutil.copytree(scen_dir, d)
    demo = d / "demo_0.csv"
    before = demo.read_bytes()
    base = ["plan", str(d), "--start", "3,0", "--goal", "3,9", "--risk", "cvar"]
    assert cli.main([*base, "--out", str(demo)]) == 2
    assert f"--out: {demo} is a file of the scenario tiny" in one_error_line(capsys, "plan")
    assert demo.read_bytes() == before
    assert cli.main([*base, "--out", str(d / "path.csv")]) == 0  # a new file in its folder
    capsys.readouterr()
    # a scenario whose passable image has the name of a fit output, fitted into its folder
    m = yaml.safe_load((d / "scenario.yaml").read_text())
    Image.fromarray(np.full((7, 10), 255, np.uint8)).save(d / "costmap.pgm")
    m["passable"] = "costmap.pgm"
    (d / "scenario.yaml").write_text(yaml.safe_dump(m))
    assert rj.load_scenario(d).files[0] == (d / "scenario.yaml").resolve()
    assert (d / "costmap.pgm").resolve() in rj.load_scenario(d).files
    assert cli.main(["fit", str(d), "--out", str(d), "--no-progress"]) == 2
    assert "costmap.pgm is a file of the scenario tiny" in one_error_line(capsys, "fit")


def test_a_layer_of_values_is_not_planned_on(scen_dir, tmp_path, capsys):
    """The uncertainty layer (0 sure .. 1) given as --costmap: 'costmap costs must be
    positive' did not say which file or why; now it names both."""
    out = tmp_path / "fit"
    assert cli.main(["fit", str(scen_dir), "--out", str(out), "--no-progress"]) == 0
    capsys.readouterr()
    layer = out / "costmap_uncertainty.yaml"
    argv = ["plan", str(scen_dir), "--start", "3,0", "--goal", "3,9", "--costmap", str(layer)]
    assert cli.main(argv) == 2
    line = one_error_line(capsys, "plan")
    assert f"the costmap {layer} has costs down to 0" in line and "not a traversal" in line
