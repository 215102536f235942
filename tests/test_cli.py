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
    for bad in ("1:2", "a:b:3", "1:2:0", "", "nan", "1,,x", "inf"):
        with pytest.raises(ValueError, match="bad --betas"):
            parse_numbers(bad, "--betas")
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
