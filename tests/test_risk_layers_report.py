"""The risk-layers report on the small village (§11.1)."""

import csv

import numpy as np
import pytest

from rabrl_jax.experiments import risk_layers_report


@pytest.mark.slow
def test_small_report(tmp_path):
    res = risk_layers_report.run(tmp_path, small=True)
    assert (tmp_path / "risk_layers.png").is_file() and (tmp_path / "risk_layers.md").is_file()
    with open(tmp_path / "risk_layers.csv") as fh:
        rows = list(csv.DictReader(fh))
    posts = risk_layers_report.POSTERIORS
    planners = risk_layers_report.PLANNERS
    assert len(rows) == len(res["records"]) == len(posts) * 3 * len(planners)
    for r in res["records"]:
        # the layer's bound: the summed cell CVaRs are never below the path's exact CVaR
        assert r["cell_cvar_sum"] >= r["cvar"] - 1e-9 * r["cvar"]
        assert r["cvar"] >= r["mean_cost"] - 1e-9 and 0.0 <= r["risk"] <= 1.0
    for name in posts:
        for t in {r["scenario"] for r in res["records"]}:
            by = {
                r["planner"]: r
                for r in res["records"]
                if (r["posterior"], r["scenario"]) == (name, t)
            }
            # cvar_plan minimises the exact CVaR: no Dijkstra path does better
            best = by["cvar_plan"]["cvar"]
            assert all(best <= by[p]["cvar"] + 1e-6 * best for p in planners)
    assert "| posterior | scenario | planner |" in res["markdown"]
    assert np.isfinite(res["seconds"])


def test_main_help_says_what_each_option_does(capsys):
    with pytest.raises(SystemExit):
        risk_layers_report.main(["--help"])
    out = capsys.readouterr().out
    assert "output folder (results/risk_layers)" in out
    assert f"CVaR level in (0, 1] ({risk_layers_report.ALPHA})" in out
