"""The operator-loop report (§11.2) on the reduced village."""

import numpy as np
import pytest

from rabrl_jax.experiments import operator_loop


@pytest.mark.slow  # about 100 s of CPU: two active rounds with refits on the small village
def test_small_run(tmp_path):
    res = operator_loop.run(tmp_path, small=True)
    for name in ("results.md", "rounds.csv", "operator_loop.png"):
        assert (tmp_path / name).is_file(), name
    demo, ques = res["demonstrations"], res["questions"]
    assert [r["round"] for r in demo] == [0, 1, 2] == [r["round"] for r in ques]
    for r in demo[1:]:
        assert r["max_dlogp"] < 1e-4  # update equals the refit (float32)
        assert r["update_s"] > 0 and r["refit_s"] > 0
    # the hidden mud weight is -2: the answers to the top questions about mud lower its entropy
    assert ques[-1]["H_mud"] < ques[0]["H_mud"] - 0.3
    assert np.isclose(ques[-1]["minutes"], 2 * operator_loop.QUESTION_MINUTES)
    assert demo[-1]["minutes"] > 2 * operator_loop.DRIVE_SETUP_MINUTES
    assert "| round |" in res["markdown"] and "per minute" in res["markdown"]


def test_main_help_says_what_each_option_does(capsys):
    with pytest.raises(SystemExit):
        operator_loop.main(["--help"])
    out = capsys.readouterr().out
    assert "output folder (results/operator_loop)" in out
    assert f"rounds of each strategy ({operator_loop.NUM_ROUNDS})" in out
