"""The §11 experiment (CVaR plans against the entropy rule, active queries) on the reduced
village."""

import numpy as np
import pytest

from rabrl_jax.experiments import cvar_and_queries


def check_outputs(res, out):
    for name in (
        "results.md",
        "plans.csv",
        "active.csv",
        "risk_vs_length.png",
        "active_entropy.png",
    ):
        assert (out / name).is_file(), name
    md = res["markdown"]
    assert "## (a) Risk and path length" in md and "## (b) Mud's entropy per round" in md
    plans = res["plans"]

    def mean(model, key):
        return np.mean([r[key] for r in plans if r["model"] == model])

    # the entropy rule and a risk-averse CVaR plan keep off the unseen mud; the baseline crosses
    assert mean("entropy rule", "risk") == 0.0
    assert mean("cvar 0.25", "risk") == 0.0
    assert mean("maxent", "risk") > 0.3
    # each CVaR plan is optimal for its own criterion up to the LP gap it reports
    for r in plans:
        if "lp_gap" in r:
            assert r["lp_gap"] >= -1e-6


@pytest.mark.slow  # about 30 s of CPU: the whole pipeline, tiny settings
def test_small_run_tiny_settings(tmp_path):
    res = cvar_and_queries.run(
        tmp_path, small=True, num_rounds=1, alphas=(0.25, 1.0), num_draws=4, points=2,
        progress=False,
    )  # fmt: skip
    check_outputs(res, tmp_path)
    act = res["active"]
    assert {r["strategy"] for r in act} == {"active", "random"}
    assert len(act) == 4  # 2 strategies x (round 0, round 1)
    h0 = [r["H_mud"] for r in act if r["round"] == 0]
    assert h0[0] == h0[1] and h0[0] > 0.99  # both start from the training posterior
    a1 = next(r for r in act if r["strategy"] == "active" and r["round"] == 1)
    assert a1["demo_moves"] > 0 and a1["query"]


@pytest.mark.slow
def test_small_run_default(tmp_path):
    res = cvar_and_queries.run(tmp_path, small=True, progress=False)
    check_outputs(res, tmp_path)
    act = res["active"]
    last = max(r["round"] for r in act)
    ha = [r["H_mud"] for r in act if r["strategy"] == "active" and r["round"] == last]
    assert np.mean(ha) < 1.0
