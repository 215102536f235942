"""The issue's "what must come out" checks on a short rendered drive (§9.2, 9.3).

Render -> simulate over-segmentation -> project -> traversal evidence -> refine with
epsilon = 0.8, for the source's three simulator experiments, at 160x120.

The simulator is random: in experiment 3 a rare label (index 0 of a terrain, drawn for
0.8 * 0.8 * 0.008 = 0.5 % of a terrain's superpixels) collects only a handful of
traversal hits on such a short drive and is sometimes discarded or mis-assigned. The full
claim is checked at fixed seeds; the claims that hold for every seed are checked for labels
drawn at least 7 % of the time (indices 1-3).
"""

import numpy as np
import pytest

from perception.classes import TERRAIN_CLASSES
from perception.simulate import label_space
from rabrl_jax.experiments.perception_sim import EPSILON, prepare_drive, run, run_experiment

N_TERRAIN_LABELS = 12


@pytest.fixture(scope="module", autouse=True)
def segment_each_frame_once():
    """SLIC depends only on the frame and its settings, not on the experiment or the seed: the
    six experiments on the drive segment the same 60 frames, so each frame is segmented once
    (the same ids each time; SLIC is most of their time)."""
    from perception import simulate

    real, memo = simulate.superpixels, {}

    def once(gt, n_segments=400, compactness=10.0, image=None):
        if image is not None:
            return real(gt, n_segments, compactness, image)
        g = np.asarray(gt)
        key = (g.shape, g.dtype.str, g.tobytes(), int(n_segments), float(compactness))
        if key not in memo:
            memo[key] = real(g, n_segments, compactness)
        return memo[key].copy()

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(simulate, "superpixels", once)
        yield


@pytest.fixture(scope="module")
def drive():
    return prepare_drive(frames=60, size=(160, 120))


@pytest.fixture(scope="module")
def results(drive):
    return {e: run_experiment(e, drive, seed=e, n_segments=400) for e in (1, 2, 3)}


def test_demonstrations_cover_each_terrain(drive):
    assert sorted(set(drive["demo_terrains"])) == [0, 1, 2]
    assert all(len(c) > 20 for c in drive["demo_cells"])


def test_experiment1_one_label_per_terrain_and_exact_refined_frames(results, drive):
    res = results[1]
    ref = res["refinement"]
    assert ref.epsilon == EPSILON
    sp = res["space"]
    terr = sp.label_class[:N_TERRAIN_LABELS]
    # All twelve terrain labels have evidence and merge into exactly one per terrain.
    assert ref.has_evidence[:N_TERRAIN_LABELS].all()
    np.testing.assert_array_equal(ref.assignment[:N_TERRAIN_LABELS], terr)
    np.testing.assert_array_equal(ref.terrain_channels, [0, 1, 2])
    assert not ref.discarded.any()
    for row in res["counts"][:3]:
        assert (row["initial"], row["mapped"], row["final"]) == (4, 4, 1)
    # Refined frames equal the ground truth on terrain pixels: exactly where the
    # superpixel's majority class is the pixel's class, and on > 99 % of all of them.
    gt = drive["gt"]
    sim_majority = res["majority"]
    terr_px = np.isin(gt, TERRAIN_CLASSES)
    agree = terr_px & (sim_majority == gt)
    np.testing.assert_array_equal(res["refined"][agree], gt[agree])
    assert res["terrain_pixel_accuracy_vs_gt"] > 0.99


def test_experiment2_noisy_labels_found_and_discarded(results):
    res = results[2]
    ref = res["refinement"]
    noisy = res["space"].noisy
    assert len(noisy) == 2
    assert (ref.entropy[noisy] > 0.95).all()
    assert ref.discarded[noisy].all()
    # Nothing else is discarded; the terrain labels map to their terrains.
    assert not ref.discarded[:N_TERRAIN_LABELS].any()
    terr = res["space"].label_class[:N_TERRAIN_LABELS]
    ok = ref.has_evidence[:N_TERRAIN_LABELS]
    np.testing.assert_array_equal(ref.assignment[:N_TERRAIN_LABELS][ok], terr[ok])
    assert [r["final"] for r in res["counts"] if r["class"] == "noise"] == [0]


def test_experiment3_noise_discarded_terrain_labels_mapped_to_true_terrain(results):
    res = results[3]
    ref = res["refinement"]
    sp = res["space"]
    assert ref.discarded[sp.noisy].all()
    terr = sp.label_class[:N_TERRAIN_LABELS]
    ev = ref.has_evidence[:N_TERRAIN_LABELS]
    np.testing.assert_array_equal(ref.assignment[:N_TERRAIN_LABELS][ev], terr[ev])
    np.testing.assert_array_equal(ref.terrain_channels, [0, 1, 2])


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_experiment3_common_labels_for_other_seeds(drive, seed):
    res = run_experiment(3, drive, seed=seed, n_segments=400)
    ref = res["refinement"]
    sp = label_space(res["config"])
    assert ref.discarded[sp.noisy].all() and (ref.entropy[sp.noisy] > 0.9).all()
    common = np.flatnonzero((sp.label_class >= 0) & (sp.label_class < 3) & (sp.label_index > 0))
    np.testing.assert_array_equal(ref.assignment[common], sp.label_class[common])


def test_run_writes_tables_and_figures(tmp_path):
    out = run(tmp_path / "o", seed=0, frames=8, size=(64, 48), n_segments=100, experiments=(2,))
    assert set(out) == {2}
    for name in ("exp2_evidence", "exp2_entropy", "exp2_counts"):
        assert (tmp_path / "o" / f"{name}.md").read_text().startswith("## Experiment 2")
        assert (tmp_path / "o" / f"{name}.csv").read_text().splitlines()[0]
    assert (tmp_path / "o" / "exp2_frame.png").stat().st_size > 1000
    assert (tmp_path / "o" / "summary.md").exists()
    rows = out[2]["entropy"]
    assert len(rows) == 17 and {"label", "entropy", "decision", "terrain"} <= set(rows[0])


def test_refined_feature_map_for_the_engine(drive, results):
    from perception.camera import ground_rays, project_stream
    from perception.evidence import label_shares
    from perception.refine import terrain_feature_map

    res = results[2]
    ref = res["refinement"]
    rays = ground_rays(drive["camera"], max_range=12.0)
    counts = project_stream(
        res["labels"], drive["frame_poses"], rays, drive["grid"], res["space"].n_labels
    )
    phi = terrain_feature_map(label_shares(counts), ref)
    assert phi.shape == (*drive["grid"].shape, ref.n_channels)
    assert ref.n_channels == 3 + len(ref.unmapped_labels)
    assert np.isfinite(phi).all() and phi.min() >= 0 and phi.sum(axis=-1).max() <= 1 + 1e-9
    # On each demonstration's cells its own terrain channel dominates.
    for cells, j in zip(drive["demo_cells"], drive["demo_terrains"], strict=True):
        seen = phi[cells[:, 0], cells[:, 1]].sum(axis=-1) > 0
        f = phi[cells[seen, 0], cells[seen, 1]]
        assert (f.argmax(axis=-1) == j).mean() > 0.9


@pytest.mark.slow
def test_default_experiments_end_to_end(tmp_path):
    out = run(tmp_path, seed=0)
    ref1, ref2, ref3 = (out[e]["refinement"] for e in (1, 2, 3))
    np.testing.assert_array_equal(ref1.assignment[:12], np.repeat([0, 1, 2], 4))
    for ref, res in ((ref2, out[2]), (ref3, out[3])):
        noisy = res["space"].noisy
        assert ref.discarded[noisy].all() and (ref.entropy[noisy] > 0.95).all()
    assert out[1]["terrain_pixel_accuracy_vs_gt"] > 0.99
