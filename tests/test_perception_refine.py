"""Label refinement (§9.2, (4.1)-(4.5)) on hand-made evidence tables."""

import math

import numpy as np
import pytest

from perception.camera import MapGrid
from perception.evidence import (
    label_colocation,
    label_occupancy,
    label_shares,
    poses_to_cells,
    traversal_evidence,
)
from perception.refine import (
    class_counts,
    refine_label_image,
    refine_labels,
    refined_channel_names,
    refined_one_hot,
    terrain_feature_map,
)


def h2(*p):
    """Normalised entropy by hand."""
    return -sum(x * math.log2(x) for x in p if x > 0) / math.log2(len(p))


def test_hand_table_two_terrains():
    # Columns sum to 6 and 8.
    e = np.array([[4, 0], [0, 6], [2, 2], [0, 0]])
    r = refine_labels(e, 0.8)
    np.testing.assert_allclose(r.sigma, [[4 / 6, 0], [0, 6 / 8], [2 / 6, 2 / 8], [0, 0]])
    # rho(2) = (1/3, 1/4) / (7/12) = (4/7, 3/7)
    np.testing.assert_allclose(r.rho[2], (4 / 7, 3 / 7))
    np.testing.assert_allclose(r.entropy[:3], [0.0, 0.0, h2(4 / 7, 3 / 7)])
    assert math.isnan(r.entropy[3]) and np.isnan(r.rho[3]).all()
    np.testing.assert_array_equal(r.discarded, [False, False, True, False])
    np.testing.assert_array_equal(r.assignment, [0, 1, -1, -1])
    np.testing.assert_array_equal(r.has_evidence, [True, True, True, False])
    np.testing.assert_array_equal(r.terrain_channels, [0, 1])
    np.testing.assert_array_equal(r.unmapped_labels, [3])
    np.testing.assert_array_equal(r.channel_of_label, [0, 1, -1, 2])
    assert r.n_channels == 3 and r.features is None and r.counts is None


def test_normalisation_per_terrain_before_argmax_and_entropy():
    # Raw counts favour terrain 0 for label 0 (10 > 3), but terrain 1's demonstration is
    # short: sigma = (10/100, 3/4) -> terrain 1 (4.2), (4.4).
    e = np.array([[10, 3], [90, 1]])
    r = refine_labels(e, 1.0)
    np.testing.assert_allclose(r.sigma[0], (0.1, 0.75))
    assert r.assignment[0] == 1 and r.assignment[1] == 0
    np.testing.assert_allclose(r.entropy[0], h2(0.1 / 0.85, 0.75 / 0.85))
    # Evidence (5, 50) with column totals (10, 100): sigma (0.5, 0.5) -> H = 1 exactly.
    e2 = np.array([[5, 50], [5, 50]])
    r2 = refine_labels(e2, 0.8)
    np.testing.assert_allclose(r2.entropy, [1.0, 1.0])
    assert r2.discarded.all()
    # Scaling a terrain's column (more demonstrations) changes nothing.
    e3 = np.array([[4, 1, 0], [1, 3, 1], [0, 1, 5], [0, 0, 0]], dtype=float)
    a, b = refine_labels(e3, 0.8), refine_labels(e3 * [1, 7, 0.5], 0.8)
    np.testing.assert_allclose(a.entropy, b.entropy, equal_nan=True)
    np.testing.assert_array_equal(a.assignment, b.assignment)


def test_three_terrains_hand_entropy():
    e = np.array([[8, 1, 1], [0, 9, 0], [1, 0, 9], [1, 0, 0]])  # totals 10, 10, 10
    r = refine_labels(e, 0.5)
    np.testing.assert_allclose(r.entropy[0], h2(0.8, 0.1, 0.1))
    np.testing.assert_allclose(r.entropy[2], h2(0.1, 0.0, 0.9))
    assert r.entropy[0] > 0.5 and r.discarded[0]
    np.testing.assert_array_equal(r.assignment, [-1, 1, 2, 0])


def test_ties_and_epsilon_boundary():
    e = np.array([[3, 3], [3, 0], [0, 3]])
    # H(label 0) = 1: kept at epsilon = 1 (discard only H > epsilon), tie -> lowest index.
    r = refine_labels(e, 1.0)
    assert not r.discarded[0] and r.assignment[0] == 0
    assert refine_labels(e, 0.999).discarded[0]
    # H exactly equal to epsilon is kept.
    e2 = np.array([[1, 3], [3, 1]])  # totals 4, 4: rho = (1/4, 3/4)
    h = h2(0.25, 0.75)
    r2 = refine_labels(e2, h)
    assert not r2.discarded.any()
    np.testing.assert_array_equal(r2.assignment, [1, 0])
    # epsilon = 0 keeps only labels seen by a single terrain.
    r3 = refine_labels(np.array([[2, 0], [1, 1], [0, 5]]), 0.0)
    np.testing.assert_array_equal(r3.discarded, [False, True, False])


def test_single_terrain_entropy_zero():
    r = refine_labels(np.array([[2], [0], [5]]), 0.8)
    np.testing.assert_array_equal(r.entropy[[0, 2]], [0.0, 0.0])
    assert math.isnan(r.entropy[1])
    np.testing.assert_array_equal(r.assignment, [0, -1, 0])


def test_merged_features_and_unmapped_features():
    e = np.array([[2, 0], [6, 0], [0, 4], [0, 0], [1, 1]])
    f = np.array([[0.0, 10.0], [4.0, 2.0], [1.0, 1.0], [9.0, 9.0], [100.0, 100.0]])
    r = refine_labels(e, 0.8, features=f)
    # Terrain 0: labels 0, 1 weighted by evidence 2, 6 (4.5).
    np.testing.assert_allclose(r.features[0], (2 * f[0] + 6 * f[1]) / 8)
    np.testing.assert_allclose(r.features[1], f[2])
    np.testing.assert_allclose(r.features[2], f[3])  # unmapped label kept as it is
    assert r.features.shape == (3, 2) and r.discarded[4]


def test_count_table_per_class():
    # Classes: 0 grass (labels 0, 1), 1 gravel (2, 3), 2 sky (4), noise (5).
    e = np.array([[5, 0], [3, 0], [0, 4], [0, 0], [0, 0], [2, 2]])
    r = refine_labels(
        e, 0.8, label_classes=[0, 0, 1, 1, 2, -1], class_names=["grass", "gravel", "sky"]
    )
    rows = {row["class"]: row for row in r.counts.rows()}
    assert rows["grass"] == {
        "class": "grass",
        "initial": 2,
        "discarded": 0,
        "mapped": 2,
        "unmapped": 0,
        "final": 1,
    }
    assert rows["gravel"] == {
        "class": "gravel",
        "initial": 2,
        "discarded": 0,
        "mapped": 1,
        "unmapped": 1,
        "final": 2,
    }
    assert rows["sky"] == {
        "class": "sky",
        "initial": 1,
        "discarded": 0,
        "mapped": 0,
        "unmapped": 1,
        "final": 1,
    }
    assert rows["noise"] == {
        "class": "noise",
        "initial": 1,
        "discarded": 1,
        "mapped": 0,
        "unmapped": 0,
        "final": 0,
    }
    direct = class_counts(r.assignment, r.discarded, r.has_evidence, [0, 0, 1, 1, 2, -1])
    assert direct.names == ("class 0", "class 1", "class 2", "noise")
    np.testing.assert_array_equal(direct.final, r.counts.final)


def test_refined_images_and_feature_maps():
    e = np.array([[5, 0], [3, 0], [0, 4], [0, 0], [2, 2]])
    r = refine_labels(e, 0.8)  # channels: terrain 0, terrain 1, unmapped label 3
    img = np.array([[0, 1, 2], [3, 4, -1]])
    np.testing.assert_array_equal(refine_label_image(img, r), [[0, 0, 1], [2, -1, -1]])
    oh = refined_one_hot(img, r)
    assert oh.shape == (2, 3, 3)
    np.testing.assert_array_equal(oh.sum(axis=-1), [[1, 1, 1], [1, 0, 0]])
    assert refined_channel_names(r, ["grass", "road"], list("abcde")) == [
        "grass",
        "road",
        "unmapped d",
    ]
    grids = np.zeros((5, 2, 2))
    grids[0, 0, 0], grids[1, 0, 0], grids[4, 0, 0] = 0.25, 0.5, 0.25
    grids[2, 1, 1], grids[3, 0, 1] = 1.0, 1.0
    fm = terrain_feature_map(grids, r)
    assert fm.shape == (2, 2, 3)
    np.testing.assert_allclose(fm[0, 0], (0.75, 0.0, 0.0))  # discarded label 4 dropped
    np.testing.assert_allclose(fm[1, 1], (0.0, 1.0, 0.0))
    np.testing.assert_allclose(fm[0, 1], (0.0, 0.0, 1.0))
    fmax = terrain_feature_map(grids > 0, r, reduce="max")
    np.testing.assert_allclose(fmax[0, 0], (1.0, 0.0, 0.0))


@pytest.mark.parametrize(
    "evidence, epsilon, match",
    [
        (np.array([1.0, 2.0]), 0.5, "shape"),
        (np.array([[1.0, np.nan]]), 0.5, "finite"),
        (np.array([[1.0, -1.0], [1.0, 2.0]]), 0.5, "non-negative"),
        (np.array([[1.0, 0.0], [2.0, 0.0]]), 0.5, "no evidence"),
        (np.array([[1.0, 1.0]]), 1.5, "epsilon"),
        (np.array([[1.0, 1.0]]), -0.1, "epsilon"),
        (np.array([[1.0, 1.0]]), float("nan"), "epsilon"),
    ],
)
def test_refine_rejects_bad_input(evidence, epsilon, match):
    with pytest.raises(ValueError, match=match):
        refine_labels(evidence, epsilon)


def test_refine_rejects_bad_features_and_images():
    e = np.array([[1, 0], [0, 1]])
    with pytest.raises(ValueError, match="features"):
        refine_labels(e, 0.5, features=np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        refine_labels(e, 0.5, features=np.array([[np.nan], [0.0]]))
    r = refine_labels(e, 0.5)
    with pytest.raises(ValueError, match="out of range"):
        refine_label_image(np.array([[2]]), r)
    with pytest.raises(ValueError):
        terrain_feature_map(np.zeros((3, 2, 2)), r)


def test_traversal_evidence_hand_counts():
    occ = np.zeros((3, 2, 3), dtype=bool)
    occ[0, 0, :] = True  # label 0 on row 0
    occ[1, 1, :] = True  # label 1 on row 1
    occ[2, :, 2] = True  # label 2 on column 2
    demos = [np.array([[0, 0], [0, 1], [0, 2]]), np.array([[1, 2], [1, 1]]), np.array([[1, 0]])]
    e = traversal_evidence(occ, demos, [0, 1, 1])
    # Terrain 0: 3 states on row 0 (one in column 2). Terrain 1: 3 states on row 1.
    np.testing.assert_array_equal(e, [[3, 0], [0, 3], [1, 1]])
    shares = occ / np.maximum(occ.sum(axis=0), 1)
    np.testing.assert_allclose(
        traversal_evidence(shares, demos, [0, 1, 1]), [[2.5, 0], [0, 2.5], [0.5, 0.5]]
    )
    with pytest.raises(ValueError, match="no demonstration"):
        traversal_evidence(occ, demos, [0, 2, 2])
    with pytest.raises(ValueError, match="outside"):
        traversal_evidence(occ, [np.array([[2, 0]])], [0])
    with pytest.raises(ValueError, match="terrains"):
        traversal_evidence(occ, demos, [0, 1])


def test_poses_to_cells():
    g = MapGrid(4, 4, 1.0)
    cells = poses_to_cells(
        np.array([[0.1, 0.1, 0.0], [0.5, 0.9, 0.0], [1.2, 0.1, 0.0], [1.5, 2.5, 0.3]]), g
    )
    np.testing.assert_array_equal(cells, [[0, 0], [0, 1], [2, 1]])
    assert len(poses_to_cells(np.array([[0.1, 0.1], [0.2, 0.2]]), g, dedupe=False)) == 2
    # metres and the map's extent, not "(np.float64(5.0), np.float64(0.0))"
    with pytest.raises(ValueError, match=r"pose 1 at \(5.00, 0.00\) m is off the map \(x 0..4 m"):
        poses_to_cells(np.array([[0.1, 0.1], [5.0, 0.0]]), g)


def test_occupancy_and_shares():
    counts = np.zeros((3, 2, 2), dtype=np.int64)
    counts[:, 0, 0] = (1, 3, 0)
    counts[2, 1, 1] = 2
    occ = label_occupancy(counts, min_hits=2)
    assert occ[1, 0, 0] and not occ[0, 0, 0] and occ[2, 1, 1] and occ.sum() == 2
    sh = label_shares(counts)
    np.testing.assert_allclose(sh[:, 0, 0], (0.25, 0.75, 0.0))
    np.testing.assert_allclose(sh.sum(axis=0), [[1.0, 0.0], [0.0, 1.0]])
    with pytest.raises(ValueError):
        label_occupancy(counts, min_hits=0)
    with pytest.raises(ValueError):
        label_shares(-counts)


def test_split_evidence_is_left_unmapped_not_mapped_wholesale():
    # 4 terrains; label 2 holds 49 / 45 / 6 of its evidence on terrains 0, 1, 3: entropy
    # 0.63 < 0.8 keeps it, and the source's rule maps it wholesale to terrain 0
    e = np.array(
        [[10.0, 0, 0, 0], [0, 10.0, 0, 0], [4.9, 4.5, 0, 0.6], [0, 0, 10.0, 0], [0, 0, 0, 10.0]]
    )
    src = refine_labels(e, 0.8)
    sigma = e / e.sum(0)
    rho = sigma[2] / sigma[2].sum()
    h = -(rho[rho > 0] * np.log2(rho[rho > 0])).sum() / 2.0
    assert src.entropy[2] == pytest.approx(h) and h < 0.8
    assert src.assignment[2] == 0 and not src.doubtful.any()
    r = refine_labels(e, 0.8, min_purity=2 / 3)
    np.testing.assert_allclose(r.purity, [1.0, 1.0, rho.max(), 1.0, 1.0])
    assert r.doubtful.tolist() == [False, False, True, False, False]
    assert r.assignment.tolist() == [0, 1, -1, 2, 3]
    assert r.unmapped_labels.tolist() == [2] and r.unmapped[2] and not r.discarded[2]
    assert r.channel_of_label.tolist() == [0, 1, 4, 2, 3]
    # a label without evidence has no purity; a pure one is mapped whatever min_purity
    e2 = np.vstack([e, np.zeros(4)])
    r2 = refine_labels(e2, 0.8, min_purity=1.0)
    assert np.isnan(r2.purity[5]) and r2.unmapped[5] and not r2.doubtful[5]
    assert r2.assignment[0] == 0 and r2.doubtful[2]
    with pytest.raises(ValueError, match="min_purity"):
        refine_labels(e, 0.8, min_purity=1.5)


def test_weak_labels_adopt_the_nearest_terrain_prototype_within_reach():
    """Step 7 against a hand-made case: a label that only touches a demonstration takes the
    terrain its features are near; one near nothing keeps its evidence or stays unmapped."""
    ev = np.array(
        [
            [10.0, 0.0],  # L0 strong, terrain 0
            [0.0, 8.0],  # L1 strong, terrain 1
            [0.0, 0.01],  # L2 weak on terrain 1, features at terrain 0's prototype
            [0.0, 0.0],  # L3 no evidence, far from both: unmapped
            [0.0, 0.3],  # L4 weak, far from both: keeps its evidence (terrain 1)
            [0.0, 0.0],  # L5 no evidence, near terrain 1: adopted
        ]
    )
    feats = np.array([[0.0, 0.0], [10.0, 0.0], [0.5, 0.0], [0.0, 30.0], [5.0, 20.0], [9.0, 1.0]])
    plain = refine_labels(ev, 0.8, features=feats)
    assert plain.assignment.tolist() == [0, 1, 1, -1, 1, -1] and not plain.adopted.any()
    r = refine_labels(ev, 0.8, features=feats, min_evidence=1.0, adopt_within=2.0)
    assert r.assignment.tolist() == [0, 1, 0, -1, 1, 1]
    assert r.adopted.tolist() == [False, False, True, False, False, True]
    assert r.unmapped_labels.tolist() == [3] and r.unmapped.tolist() == [0, 0, 0, 1, 0, 0]
    assert r.channel_of_label.tolist() == [0, 1, 0, 2, 1, 1]
    # terrain 0's merged feature (4.5) is weighted by evidence: the adopted L2 adds nothing
    np.testing.assert_allclose(r.features[0], feats[0])
    # L5 is 1.41 from terrain 1's prototype (Euclidean), 2 under the L1 norm
    r1 = refine_labels(ev, 0.8, features=feats, min_evidence=1.0, adopt_within=1.4)
    assert r1.assignment.tolist() == [0, 1, 0, -1, 1, -1] and r1.unmapped_labels.tolist() == [3, 5]
    for within, want in ((2.0, 1), (1.9, -1)):
        l1 = refine_labels(
            ev, 0.8, features=feats, min_evidence=1.0, adopt_within=within,
            distance=lambda a, b: np.abs(np.asarray(a) - np.asarray(b)).sum(-1),
        )  # fmt: skip
        assert l1.assignment[5] == want
    with pytest.raises(ValueError, match="needs the labels' features"):
        refine_labels(ev, 0.8, min_evidence=1.0, adopt_within=2.0)
    # within inf: every weak label takes its nearest prototype (L3, L4 too; L4 lies as far
    # from both, the lower index wins); with adopt_mapped=False the weak L2 and L4, mapped
    # on their own evidence, keep terrain 1
    ri = refine_labels(ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.inf)
    assert ri.assignment.tolist() == [0, 1, 0, 0, 0, 1] and ri.unmapped_labels.size == 0
    rk = refine_labels(
        ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.inf, adopt_mapped=False
    )
    assert rk.assignment.tolist() == [0, 1, 1, 0, 1, 1]
    assert rk.adopted.tolist() == [False, False, False, True, False, True]
    with pytest.raises(ValueError, match="adopt_within"):
        refine_labels(ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.nan)
    # labels marked no_adopt (e.g. mostly above the horizon) keep what their evidence gave:
    # L3 and L5 (no evidence) stay unmapped, L2 keeps terrain 1
    skip = np.array([False, False, True, True, False, True])
    rn = refine_labels(
        ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.inf, no_adopt=skip
    )
    assert rn.assignment.tolist() == [0, 1, 1, -1, 0, -1]
    assert rn.adopted.tolist() == [False, False, False, False, True, False]
    assert rn.unmapped_labels.tolist() == [3, 5]
    with pytest.raises(ValueError, match="no_adopt"):
        refine_labels(ev, 0.8, features=feats, adopt_within=1.0, no_adopt=np.ones(3, bool))


def test_adoption_reach_is_calibrated_from_the_demonstrated_terrains_own_spread():
    """Step 7 with adopt_z against a hand computation: the reach is the mean plus z standard
    deviations of the strong labels' distances to their own terrain's prototype; a weak
    label farther from every prototype (a terrain never driven) stays unknown."""
    ev = np.array(
        [
            [6.0, 0.0],  # L0 strong, terrain 0
            [2.0, 0.0],  # L1 strong, terrain 0
            [0.0, 5.0],  # L2 strong, terrain 1
            [0.0, 0.0],  # L3 no evidence, near terrain 0
            [0.0, 0.0],  # L4 no evidence, far from both (never-driven terrain)
            [0.0, 0.2],  # L5 weak on terrain 1, features just past the reach of terrain 0
        ]
    )
    feats = np.array([[0.0, 0.0], [4.0, 0.0], [20.0, 0.0], [1.5, 1.0], [10.0, 9.0], [1.0, 3.0]])
    # prototypes: terrain 0 at the evidence-weighted (6 * 0 + 2 * 4) / 8 = 1, terrain 1 at 20
    own = np.array([1.0, 3.0, 0.0])  # L0, L1 to (1, 0); L2 to (20, 0)
    for z in (0.0, 1.0, 2.0):
        reach = own.mean() + z * own.std()
        r = refine_labels(ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.inf, adopt_z=z)
        np.testing.assert_allclose(r.adopt_reach, reach)
        want3 = np.hypot(0.5, 1.0) <= reach
        assert r.adopted[3] == want3 and r.assignment[3] == (0 if want3 else -1)
        assert not r.adopted[4] and r.assignment[4] == -1 and 4 in r.unmapped_labels
        assert r.remote[4] and r.remote[3] != want3
        want5 = 3.0 <= reach  # L5 is 3 from terrain 0; otherwise it keeps its evidence
        assert r.assignment[5] == (0 if want5 else 1) and r.adopted[5] == want5
    # the fixed bound still caps the calibrated reach; without adopt_z it is the reach
    capped = refine_labels(
        ev, 0.8, features=feats, min_evidence=1.0, adopt_within=1.0, adopt_z=10.0
    )
    assert capped.adopt_reach == 1.0 and not capped.adopted[3]
    assert refine_labels(ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.inf).adopted[4]
    with pytest.raises(ValueError, match="adopt_z"):
        refine_labels(ev, 0.8, features=feats, min_evidence=1.0, adopt_within=1.0, adopt_z=-1)


def test_label_colocation_counts_shared_ground_by_hand():
    """C[m, n] = sum over cells of g_m g_n, against a plain loop over the cells."""
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 4, size=(4, 3, 5)).astype(float)
    g = label_shares(counts)
    want = np.zeros((4, 4))
    for a in range(4):
        for b in range(4):
            for i in range(3):
                for j in range(5):
                    want[a, b] += g[a, i, j] * g[b, i, j]
    np.testing.assert_allclose(label_colocation(g), want)
    with pytest.raises(ValueError, match="label_grids"):
        label_colocation(-g)


@pytest.mark.parametrize("min_colocated", [0.3, 0.6])
def test_weak_labels_whose_ground_is_other_terrains_stay_unmapped(min_colocated):
    """Step 8 against a hand computation of each weak label's co-location share with the
    strong labels of its own terrain: below min_colocated it is disputed (unmapped)."""
    ev = np.array(
        [
            [6.0, 0.0],  # L0 strong, terrain 0
            [0.0, 5.0],  # L1 strong, terrain 1
            [0.3, 0.0],  # L2 weak on terrain 0, lies with L0 and L1 (share 0.5)
            [0.0, 0.2],  # L3 weak on terrain 1, lies mostly with L0 (share 0.2)
            [0.0, 0.0],  # L4 no evidence, adopted by terrain 0, lies with L1 only (share 0)
            [0.0, 0.1],  # L5 weak on terrain 1, shares no ground with a strong label
        ]
    )
    feats = np.array([[0.0], [10.0], [0.5], [9.0], [0.5], [9.5]])
    c = np.zeros((6, 6))
    c[2, 0] = c[2, 1] = 1.0
    c[3, 0], c[3, 1] = 4.0, 1.0
    c[4, 1] = 2.0
    c[3, 4] = 7.0  # ground shared with another weak label does not count
    c = c + c.T
    r = refine_labels(
        ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.inf, adopt_mapped=False,
        colocation=c, min_colocated=min_colocated,
    )  # fmt: skip
    share = {2: 0.5, 3: 0.2, 4: 0.0}
    for m, s in share.items():
        assert r.disputed[m] == (s < min_colocated)
        assert (r.assignment[m] == -1) == (s < min_colocated)
        assert (m in r.unmapped_labels) == (s < min_colocated)
    assert r.assignment[0] == 0 and r.assignment[1] == 1 and not r.disputed[:2].any()
    assert r.assignment[5] == 1 and not r.disputed[5]
    assert not r.adopted[4]
    without = refine_labels(
        ev, 0.8, features=feats, min_evidence=1.0, adopt_within=np.inf, adopt_mapped=False
    )
    assert without.disputed is None and without.adopted[4] and without.assignment[3] == 1
    with pytest.raises(ValueError, match="colocation"):
        refine_labels(ev, 0.8, min_evidence=1.0, min_colocated=0.3)
    with pytest.raises(ValueError, match="min_colocated"):
        refine_labels(ev, 0.8, min_evidence=1.0, colocation=c, min_colocated=1.5)
