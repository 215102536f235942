"""rabrl ask: the top questions, the costmap refitted with answers, one-line errors before any
work (the 7 x 10 scenario of the CLI tests: XLA compiles once)."""

import re

import numpy as np
import pytest
import yaml
from cli_checks import one_error_line, write_tiny_scenario

import rabrl_jax as rj
from rabrl_jax import cli
from rabrl_jax.cli.shared import write_costmap_files
from rabrl_jax.scenarios import load_scenario

NAMES = ("grass", "asphalt", "mud")


@pytest.fixture(scope="module")
def scen_dir(tmp_path_factory):
    return write_tiny_scenario(tmp_path_factory.mktemp("scen"))


@pytest.fixture(scope="module")
def fitted(scen_dir):
    """The posterior rabrl ask fits (the CLI's defaults)."""
    scen = load_scenario(str(scen_dir))
    space = rj.RewardSpace([-2.0, -1.0, 0.0, 1.0], 3)
    c = rj.default_step_cost(scen.mdp, space, 0.3)
    post = rj.discrete_posterior(
        scen.mdp, list(scen.demos), space, beta=0.3, prior=rj.priors.modified_uniform(),
        step_cost=c,
    )  # fmt: skip
    return scen, post


def _rows(out):
    lines = out.splitlines()
    start = next(i for i, s in enumerate(lines) if s.lstrip().startswith("rank")) + 1
    return [s.split(None, 4) for s in lines[start:] if s[:4].strip().isdigit()]


def test_ask_prints_the_ranked_questions(scen_dir, fitted, capsys):
    _, post = fitted
    assert cli.main(["ask", str(scen_dir), "--top", "5", "--no-progress"]) == 0
    rows = _rows(capsys.readouterr().out)
    want = rj.suggest_questions(post, names=NAMES)[:5]
    assert [r[1] for r in rows] == [q.short for q in want]
    np.testing.assert_allclose([float(r[2]) for r in rows], [q.gain for q in want], atol=6e-4)
    assert [r[4] for r in rows] == [q.text for q in want]
    for r in rows:  # the printed short form is what --answer reads
        rj.parse_question(r[1], NAMES)


def test_ask_with_answers_writes_the_refitted_costmap(scen_dir, fitted, tmp_path, capsys):
    scen, post = fitted
    out = tmp_path / "ask"
    argv = ["ask", str(scen_dir), "--answer", "mud<grass:yes", "--answer", "mud >= 0 : no",
            "--noise", "0.1", "--out", str(out), "--no-progress"]  # fmt: skip
    assert cli.main(argv) == 0
    text = capsys.readouterr().out
    want = post.answer("mud<grass", True, noise=0.1, names=NAMES)
    want = want.answer("mud>=0", False, noise=0.1, names=NAMES)
    w = np.asarray(rj.risk_averse_weights(want, 0.01), np.float64)
    meta = yaml.safe_load((out / "weights.yaml").read_text())
    np.testing.assert_allclose(meta["weights"], w, atol=1e-9)
    np.testing.assert_allclose(meta["entropy"], want.entropy(), atol=1e-9)
    assert meta["answers"] == ["mud<grass:yes", "mud>=0:no"] and meta["answer_noise"] == 0.1
    ref = tmp_path / "ref"  # what rabrl fit writes for these weights and this posterior
    ref.mkdir()
    write_costmap_files(ref, scen.mdp, want, w, [-2.0, -1.0, 0.0, 1.0], alpha=0.1)
    for name in ("costmap", "costmap_cvar", "costmap_uncertainty"):
        assert (out / f"{name}.pgm").read_bytes() == (ref / f"{name}.pgm").read_bytes(), name
        assert (out / f"{name}.yaml").is_file()
    mud = NAMES.index("mud")
    row = next(s for s in text.splitlines() if s.startswith("mud "))
    assert float(row.split()[2]) == pytest.approx(want.entropy()[mud], abs=6e-4)
    assert "rank" in text  # the next questions follow


@pytest.fixture
def no_work(monkeypatch):
    def work(*args, **kwargs):
        raise AssertionError("work started before the inputs were checked")

    monkeypatch.setattr(rj, "discrete_posterior", work)
    monkeypatch.setattr(rj, "estimate_sweep", work)


@pytest.mark.parametrize(
    "extra,match",
    [
        (["--answer", "sand>=grass:yes"], "--answer: unknown feature 'sand'"),
        (["--answer", "grass=>mud:yes"], "--answer: cannot read the question"),
        (["--answer", "grass>mud"], "QUESTION:yes or QUESTION:no"),
        (["--answer", "grass>mud:maybe"], "must be yes or no"),
        (["--noise", "0"], r"--noise must be in \(0, 0.5\)"),
        (["--noise", "0.5"], r"--noise must be in \(0, 0.5\)"),
        (["--features", "sand"], "--features: unknown terrain"),
        (["--top", "0"], "--top"),
        (["--out", "somewhere"], "--out only applies with --answer"),  # was ignored, silently
        # a threshold the value set decides: the answer would change nothing, silently
        (["--answer", "mud>=5:yes"], r"every value of W = \{-2, -1, 0, 1\} answers no"),
        (["--answer", "mud>=-2:no"], "answers yes to 'mud>=-2'"),
        (["--values", "0,1", "--answer", "mud<0:yes"], "answers no to 'mud<0'"),
    ],
)
def test_errors_are_one_line_before_any_work(scen_dir, no_work, capsys, extra, match):
    assert cli.main(["ask", str(scen_dir), "--no-progress", *extra]) == 2
    line = one_error_line(capsys, "ask")
    assert re.search(match, line), line
