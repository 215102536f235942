"""The plan monitor (§11.3): flagged poses, unobserved cells, the cost distribution."""

import math

import numpy as np
import pytest
from risk_maps import village_like

import rabrl_jax as rj
from rabrl_jax.engine.mcmc import MCMCResult
from rabrl_jax.nav.monitor import monitor_plan

NAMES = ("grass", "asphalt", "mud")


@pytest.fixture(scope="module")
def posterior():
    mdp, _ = village_like()
    demo = rj.Demonstration([(2, c) for c in range(12)])
    space = rj.RewardSpace([-2.0, -1.0, 0.0, 1.0], 3)
    return rj.discrete_posterior(mdp, [demo], space, beta=0.5, prior=rj.priors.modified_uniform())


def test_flags_exactly_the_poses_on_uncertain_terrain(posterior):
    mdp, lab = village_like()
    h = posterior.entropy()
    assert h[2] > 0.99 and h[0] < 0.9 and h[1] < 0.9  # mud unseen, the others learned
    through = np.array([(6, c) for c in range(12)])  # crosses the mud block
    rep = monitor_plan(mdp, posterior, through, epsilon=0.01, feature_names=NAMES)
    np.testing.assert_array_equal(rep.flagged, [4, 5, 6, 7])
    np.testing.assert_array_equal(rep.uncertain_features, [2])
    np.testing.assert_array_equal(rep.terrain, lab[6])
    assert rep.entropy[5] == pytest.approx(h[2]) and rep.entropy[0] == pytest.approx(h[0])
    assert not rep.ok and "WARNING" in rep.summary and "mud" in rep.summary
    assert "4-7" in rep.summary
    around = np.array([(8, c) for c in range(12)])
    ok = monitor_plan(mdp, posterior, around, epsilon=0.01, feature_names=NAMES)
    assert ok.flagged.size == 0 and ok.ok and "verdict: OK" in ok.summary
    # a larger epsilon accepts less risk: grass and asphalt become uncertain too
    strict = monitor_plan(mdp, posterior, around, epsilon=0.9)
    assert set(strict.uncertain_features) == {0, 1, 2}
    assert strict.flagged.size == len(around)


def brute_cost(feat, w, cells, ref):
    total = 0.0
    for (r0, c0), (r1, c1) in zip(cells[:-1], cells[1:], strict=True):
        total += math.hypot(r1 - r0, c1 - c0) * (max(ref - float(feat[r1, c1] @ w), 0.0) + 1.0)
    return total


def test_cost_distribution_against_a_plain_loop():
    mdp, _ = village_like()
    rng = np.random.default_rng(0)
    samples = rng.normal(size=(10, 3))
    res = MCMCResult.from_samples(samples)
    path = np.array([(9, 0), (8, 1), (7, 2), (6, 3), (6, 4), (5, 5), (4, 6), (4, 7)])
    rep = monitor_plan(mdp, res, path, epsilon=0.01, alpha=0.2)
    ref = max(float(np.max(mdp.features_np[mdp.passable_np] @ w)) for w in samples)
    c = np.array([brute_cost(mdp.features_np, w, path, ref) for w in samples])
    # the support is the samples, each with probability 1/10 (in the support's order)
    np.testing.assert_allclose(np.sort(rep.costs[:, 0]), np.sort(c), rtol=1e-12)
    np.testing.assert_allclose(rep.costs[:, 1], 0.1)
    assert rep.cost_mean == pytest.approx(c.mean())
    top = np.sort(c)[::-1]
    assert rep.cost_cvar == pytest.approx(top[:2].mean())  # the worst 20 % of 10 samples
    assert rep.cost_interval == (pytest.approx(top[-1]), pytest.approx(top[0]))  # 5 %, 95 %
    assert rep.length_m == pytest.approx(0.5 * (5 * math.sqrt(2) + 2))


def test_poses_in_metres_and_unobserved(posterior):
    mdp, _ = village_like()
    cells = np.array([(6, c) for c in range(12)])
    xy = np.stack([1.0 + (cells[:, 1] + 0.5) * 0.5, 2.0 + (cells[:, 0] + 0.5) * 0.5], axis=1)
    a = monitor_plan(mdp, posterior, cells, epsilon=0.01)
    b = monitor_plan(mdp, posterior, xy, epsilon=0.01, units="metres")
    np.testing.assert_array_equal(a.cells, b.cells)
    np.testing.assert_array_equal(a.flagged, b.flagged)
    assert a.cost_mean == b.cost_mean
    # a sparse pose track: the gaps are filled along the line
    c = monitor_plan(mdp, posterior, xy[::3], epsilon=0.01, units="metres")
    np.testing.assert_array_equal(c.cells, cells[: 3 * ((len(cells) - 1) // 3) + 1])
    observed = np.ones(mdp.shape, bool)
    observed[6, 9:] = False
    d = monitor_plan(mdp, posterior, cells, epsilon=0.01, unknown=~observed)
    np.testing.assert_array_equal(d.unobserved, [9, 10, 11])
    assert "never observed" in d.summary
    # unobserved cells cost as rabrl_jax.costmap(unknown=) says: min(w_k) for each vector
    ref = d.costs[:, 0]
    w = posterior.support().weights
    maps = [rj.costmap(mdp, wk, reference=1.0, unknown=~observed) for wk in w]
    loop = [sum(m[r, c] * math.hypot(*s) for (r, c), s in zip(cells[1:], np.diff(cells, axis=0)))
            for m in maps]  # fmt: skip
    np.testing.assert_allclose(ref, loop, rtol=1e-12)


def test_errors(posterior):
    mdp, _ = village_like()
    with pytest.raises(ValueError, match="obstacle"):
        monitor_plan(mdp, posterior, [(1, 5), (0, 5)], epsilon=0.01)
    with pytest.raises(ValueError, match="not a move"):
        monitor_plan(mdp, posterior, [(1, 1), (1, 3)], epsilon=0.01)
    with pytest.raises(ValueError, match="off the"):
        monitor_plan(mdp, posterior, [(1, 1), (-1, 1)], epsilon=0.01)
    with pytest.raises(ValueError, match="epsilon"):
        monitor_plan(mdp, posterior, [(1, 1), (1, 2)], epsilon=2.0)
    with pytest.raises(ValueError, match="unknown"):
        monitor_plan(mdp, posterior, [(1, 1), (1, 2)], epsilon=0.1, unknown=np.ones((2, 2)))
    with pytest.raises(ValueError, match="off the"):
        monitor_plan(mdp, posterior, [(0.0, 0.0), (1.2, 2.2)], epsilon=0.1, units="metres")
    with pytest.raises(ValueError, match="units"):
        monitor_plan(mdp, posterior, [(1, 1), (1, 2)], epsilon=0.1, units="feet")


def test_epsilon_defaults_to_the_projects(posterior):
    mdp, _ = village_like()
    path = np.array([(6, c) for c in range(12)])
    a = monitor_plan(mdp, posterior, path)
    b = monitor_plan(mdp, posterior, path, epsilon=rj.engine.selection.DEFAULT_EPSILON)
    assert a.epsilon == 0.01 and a.summary == b.summary
    np.testing.assert_array_equal(a.flagged, b.flagged)


class _Fitted:
    """A fitted posterior as the monitor sees one: marginal entropies and a support."""

    def __init__(self, entropy, support):
        self._h, self._sup = np.asarray(entropy), support

    def entropy(self):
        return self._h

    def support(self, mass_tol):
        return self._sup


def test_flags_as_the_entropy_rule_does_at_epsilon_zero():
    """A marginal uniform up to float32 rounding (1 - H ~ 1e-11) is flagged at epsilon = 0, as
    rj.select_weights replaces it: one test of H >= 1 - epsilon for the monitor and the rule."""
    mdp, lab = village_like()
    h = np.array([0.3, 0.2, 1.0 - 1e-11])  # mud: no evidence
    sup = rj.Support.from_probabilities(np.array([[-1.0, 1.0, -2.0], [-1.0, 1.0, 1.0]]), [0.5, 0.5])
    through = np.array([(6, c) for c in range(12)])
    rep = monitor_plan(mdp, _Fitted(h, sup), through, epsilon=0.0)
    np.testing.assert_array_equal(rep.uncertain_features, [2])
    np.testing.assert_array_equal(rep.flagged, [4, 5, 6, 7])
    assert rj.engine.selection.is_uncertain(h, 0.0).tolist() == [False, False, True]


def test_a_threshold_that_puts_no_pose_or_every_pose_on_a_feature_is_refused(posterior):
    # threshold=nan read every pose as on no terrain: the path across the mud flagged nothing
    mdp, _ = village_like()
    through = np.array([(6, c) for c in range(12)])
    for bad in (float("nan"), 0.0, -0.5, float("inf")):
        with pytest.raises(ValueError, match="threshold must be a number > 0"):
            monitor_plan(mdp, posterior, through, threshold=bad)
    with pytest.raises(ValueError, match="threshold 1.5 is above every feature value"):
        monitor_plan(mdp, posterior, through, threshold=1.5)
    rep = monitor_plan(mdp, posterior, through, threshold=1.0)
    np.testing.assert_array_equal(rep.flagged, [4, 5, 6, 7])


def test_feature_names_given_as_one_string_are_refused(posterior):
    # feature_names="gam" named the features g, a and m in the summary
    mdp, _ = village_like()
    with pytest.raises(ValueError, match="a list of 3 names, got the string 'gam'"):
        monitor_plan(mdp, posterior, [(8, 0), (8, 1)], feature_names="gam")


def test_a_demonstration_is_a_path(posterior):
    mdp, _ = village_like()
    cells = [(8, c) for c in range(6)]
    rep = monitor_plan(mdp, posterior, rj.Demonstration(cells))
    assert rep.cost_mean == monitor_plan(mdp, posterior, cells).cost_mean
