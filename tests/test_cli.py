"""Tests of the ``rabrl`` entry point and its shared argument parsing (``rabrl_jax.cli.args``)."""

import numpy as np
import pytest

import rabrl_jax
from rabrl_jax import cli
from rabrl_jax.cli.args import Parser, allow_number_lists, join_number_lists, parse_numbers


def test_parse_numbers_ranges_and_lists():
    np.testing.assert_allclose(parse_numbers("0.1:1.0:10"), np.linspace(0.1, 1.0, 10))
    np.testing.assert_allclose(parse_numbers("-2,-1,0,1"), [-2, -1, 0, 1])
    np.testing.assert_allclose(parse_numbers("-1:1:5"), [-1, -0.5, 0, 0.5, 1])
    assert parse_numbers("0:0.3:4").tolist() == [0.0, 0.1, 0.2, 0.3]  # rounded, not 0.30000004
    assert parse_numbers(" 7 ").tolist() == [7.0]
    # rounding to 12 decimals must not overflow huge values to inf (W was "[inf, -inf]")
    assert parse_numbers("1e308,-1e308,2.5e15").tolist() == [1e308, -1e308, 2.5e15]
    for bad in ("1:2", "a:b:3", "1:2:0", "", "nan", "1,,x", "inf"):
        with pytest.raises(ValueError, match="bad --betas"):
            parse_numbers(bad, "--betas")
    with pytest.raises(ValueError, match="COUNT 1 gives START alone and STOP 1 is unused"):
        parse_numbers("0:1:1", "--betas")  # read as start:stop:step it gave [0], silently
    assert parse_numbers("0.3:0.3:1", "--betas").tolist() == [0.3]
    with pytest.raises(ValueError, match="at least 2"):
        parse_numbers("1", "--values", min_count=2)
    with pytest.raises(ValueError, match="comma list"):
        parse_numbers("0:1:3", "--values", ranges=False)


def test_join_number_lists():
    argv = ["x", "--values", "-2,-1,0", "--betas", "-1:1:5", "--beta", "-0.5", "--out", "-"]
    assert join_number_lists(argv) == [
        "x",
        "--values=-2,-1,0",
        "--betas=-1:1:5",
        "--beta=-0.5",
        "--out",
        "-",
    ]
    assert join_number_lists(["--float64", "--values", "1,2"]) == ["--float64", "--values", "1,2"]


def test_parser_reads_negative_lists_only_when_allowed():
    p = Parser(prog="t")
    p.add_argument("--values")
    with pytest.raises(SystemExit):  # plain argparse: "-2,-1" looks like an option
        p.parse_args(["--values", "-2,-1"])
    allow_number_lists(p)
    assert p.parse_args(["--values", "-2,-1"]).values == "-2,-1"
    with pytest.raises(TypeError, match="Parser"):
        import argparse

        allow_number_lists(argparse.ArgumentParser())


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"rabrl {rabrl_jax.__version__}"


def test_every_option_has_help():
    """Every option of every command says what it does (``rabrl CMD --help``)."""
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")  # noqa: SLF001 - test only
    assert sub.choices
    missing = [
        f"{name} {'/'.join(a.option_strings) or a.dest}"
        for name, p in sub.choices.items()
        for a in p._actions  # noqa: SLF001 - test only
        if not a.help
    ]
    assert not missing, f"options without help: {missing}"


def test_every_default_is_in_the_help():
    """An option with a default names it in its help, and the pipeline's config-dependent
    defaults (--frames, --beta: None in argparse) name the config's values."""
    import argparse

    from rabrl_jax.experiments.pipeline.config import BETA, PipelineConfig, default_config

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")  # noqa: SLF001 - test only
    silent = []
    for name, p in sub.choices.items():
        for a in p._actions:  # noqa: SLF001 - test only
            d = a.default
            if d in (None, False, [], argparse.SUPPRESS):
                continue
            text = [str(d)] + ([f"{d:g}"] if isinstance(d, float) else [])
            shown = {form.format(t) for t in text for form in ("({})", "(default {})")}
            if not any(t in a.help for t in shown) and "(default)" not in a.help:
                silent.append(f"{name} {'/'.join(a.option_strings)}={d!r}")
    assert not silent, f"defaults not in the help: {silent}"
    helps = {a.dest: a.help for a in sub.choices["pipeline"]._actions}  # noqa: SLF001
    assert f"({PipelineConfig().frames}; --small {default_config(True).frames})" in helps["frames"]
    assert f"({BETA:g})" in helps["beta"]
    quiet = {
        name: a.help
        for name, p in sub.choices.items()
        for a in p._actions  # noqa: SLF001 - test only
        if a.dest == "no_progress"
    }
    # demo and beyond said 'no progress bar(s)', but turn their stderr notes off too
    assert set(quiet.values()) == {"no progress notes or bars"}, quiet


def _one_error(capsys, command):
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith(f"rabrl {command}: error: "), err[0]
    return captured.out, err[0]


@pytest.mark.parametrize(
    "argv, words",
    [
        (["fit", "examples/yard", "--out", "FILE"], "--out FILE exists and is not a folder"),
        (["fit", "examples/yard", "--out", "FILE/sub"], "FILE exists and is not a folder"),
        (["demo", "--small", "--out", "FILE"], "--out FILE exists and is not a folder"),
        (["beyond", "--small", "--out", "FILE"], "--out FILE exists and is not a folder"),
        (["perception-sim", "--out", "FILE"], "--out FILE exists and is not a folder"),
        (["sweep", "examples/yard", "--betas", "0.3", "--epsilons", "0", "--out", "FILE"], "FILE"),
        (["plan", "examples/yard", "--start", "9,19", "--goal", "9,0", "--out", "DIR"], "folder"),
        (["demo", "--seed", "-1", "--small"], "--seed must be an integer >= 0, got -1"),
        (["example", "--beta", "-1"], "--beta must be >= 0, got -1.0"),
        (["example", "--epsilon", "2"], "--epsilon must be in [0, 1], got 2.0"),
        (["sweep", "examples/yard", "--betas", "0.3", "--epsilons", "2"], "--epsilons must be in"),
        (["sweep", "examples/yard", "--betas", "-1,1", "--epsilons", "0"], "--betas must be >= 0"),
        (["fit", "examples/yard", "--mcmc", "--num-samples", "0"], "--num-samples must be an"),
        (["fit", "examples/yard", "--mcmc", "--num-warmup", "-1"], "--num-warmup must be an"),
        # MCMC options without --mcmc were ignored, silently
        (["fit", "examples/yard", "--num-samples", "10"], "--num-samples only applies with --mcmc"),
        (["fit", "examples/yard", "--seed", "1", "--num-warmup", "5"], "--num-warmup, --seed only"),
    ],
)
def test_user_errors_come_first_and_name_the_option(argv, words, tmp_path, monkeypatch, capsys):
    """QA 5: bad options and unusable output paths are refused in one line before any work
    (nothing printed on stdout: no estimate, no 'compiling' line)."""
    import shutil
    from pathlib import Path

    shutil.copytree(Path(__file__).resolve().parents[1] / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "FILE").write_text("x")
    (tmp_path / "DIR").mkdir()
    assert cli.main(argv) == 2
    out, err = _one_error(capsys, argv[0])
    assert words in err
    assert out == ""


def test_check_prints_plain_cell_numbers(tmp_path, capsys):
    """QA 5: a path cell on an obstacle or off the map prints as (5, 14), not np.int64."""
    from pathlib import Path

    yard = Path(__file__).resolve().parents[1] / "examples" / "yard"
    for rows, words in [
        ("5,14\n5,13\n", "line 2: path cell 0 (5, 14) is impassable"),
        ("0,0\n0,-1\n", "line 3: path cell 1 (0, -1) is off the 16x24 map"),
    ]:
        p = tmp_path / "p.csv"
        p.write_text("row,col\n" + rows)
        assert cli.main(["check", str(yard), "--path", str(p)]) == 2
        _, err = _one_error(capsys, "check")
        assert words in err and "np." not in err


def test_beyond_parts_name_report_modules():
    """Every ``rabrl beyond --part`` runs a report module's ``run(out_dir, *, small, progress)``."""
    import importlib
    import inspect

    from rabrl_jax.cli.commands import beyond

    for part, name in beyond.PARTS.items():
        run = importlib.import_module(f"rabrl_jax.experiments.{name}").run
        params = inspect.signature(run).parameters
        assert {"small", "progress"} <= set(params), (part, list(params))


@pytest.mark.slow
def test_beyond_one_part_writes_its_folder(tmp_path, capsys):
    out = tmp_path / "b"
    assert cli.main(["beyond", "--small", "--part", "risk-layers", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "Dijkstra on CVaR layer" in printed and "1 part(s)" in printed
    assert (out / "risk-layers" / "risk_layers.md").exists()
    assert not (out / "operator").exists()


@pytest.mark.parametrize("argv", [["fit", "village", "--bogus"], ["show", "village", "extra"]])
def test_unknown_argument_names_the_command(argv, capsys):
    """An unknown option or extra argument is reported by the command, naming its help (the
    README's promise), not as ``rabrl: error: ... (see 'rabrl --help')``."""
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    _, err = _one_error(capsys, argv[0])
    assert f"unrecognized arguments: {argv[-1]}" in err
    assert err.endswith(f"(see 'rabrl {argv[0]} --help')")


def test_unknown_argument_without_a_command(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--bogus"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err == "rabrl: error: unrecognized arguments: --bogus (see 'rabrl --help')"


def test_a_closed_pipe_is_not_an_error(monkeypatch, capsys):
    """'rabrl show village | head -1' printed 'rabrl show: error: [Errno 32] Broken pipe':
    the reader going away ends the command quietly with 141, as Unix tools end."""

    class Closed:
        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            pass

    monkeypatch.setattr("sys.stdout", Closed())
    assert cli.main(["show", "village"]) == cli.BROKEN_PIPE
    assert capsys.readouterr().err == ""


def test_example_size_too_large_for_memory_names_the_largest_that_fits():
    """``rabrl example --size`` beyond the default memory budget is refused in the command's
    terms (its own ``--size``, not the library's ``memory_budget`` in bytes), and the size it
    suggests fits."""
    from types import SimpleNamespace

    from rabrl_jax.cli.commands.example import check_example_memory

    def fake(size):
        mdp = SimpleNamespace(shape=(size, size), dtype=np.dtype(np.float32))
        demos = [SimpleNamespace(goal=(0, k % 3)) for k in range(4)]
        return mdp, demos

    check_example_memory(*fake(32), 32)
    with pytest.raises(ValueError, match=r"--size 5000: .* MiB, .*use --size (\d+) or less") as e:
        check_example_memory(*fake(5000), 5000)
    side = int(str(e.value).rsplit("--size ", 1)[1].split()[0])
    assert 1000 < side < 5000
    check_example_memory(*fake(side), side)
    with pytest.raises(ValueError):
        check_example_memory(*fake(side + 2), side + 2)
