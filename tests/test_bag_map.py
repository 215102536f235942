"""rabrl_jax.experiments.pipeline.bag_map: run_bag's intermediates are the ones it used."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    from rabrl_jax.experiments.pipeline.bag import run_bag
    from rabrl_jax.experiments.pipeline.config import bag_config
    from rabrl_jax.experiments.pipeline.rendered_bag import write_second_drive

    tmp = tmp_path_factory.mktemp("bagmap")
    bag, cam_yaml, terr = write_second_drive(tmp, frames=30, size=(64, 48))
    cfg = bag_config(True)
    res = run_bag(tmp / "out", bag, camera_yaml=cam_yaml, terrains_yaml=terr, config=cfg,
                  figures=False)  # fmt: skip
    return res, cfg


def test_stages_remake_the_result(small_run):
    """The reward basis, the label counts and the evidence table come from the stages."""
    from rabrl_jax.experiments.pipeline.stages import evidence_rows, reward_basis

    res, cfg = small_run
    st = res.stages
    assert st is not None and st.epsilon == cfg.epsilon
    assert st.shares.shape == (res.n_labels, st.grid.rows, st.grid.cols)
    phi, _ = reward_basis(st.shares, st.refinement, cfg.mdp_factor, cfg.max_unmapped)
    np.testing.assert_array_equal(phi, res.phi)
    assert evidence_rows(st.refinement, list(st.plan.terrains)) == res.evidence_table
    assert {e: r.n_channels for e, r in st.refinements.items()} == res.refined_channels
    assert len(st.first.times) == res.frames


def test_pieces_remake_the_stages(small_run):
    """second_pass, demo_evidence and refine_stage on the kept model give the kept
    shares, evidence and refinement (the pieces an experiment recombines)."""
    from perception.evidence import label_shares
    from rabrl_jax.experiments.pipeline import bag_map as bm
    from rabrl_jax.experiments.pipeline.bag import BagOptions

    res, cfg = small_run
    st = res.stages
    fp = st.first
    counts, shown, _, above = bm.second_pass(
        st.source, BagOptions(), fp.model, st.rays, st.grid, {0}, len(fp.times)
    )
    assert shown.shape[0] == 1
    shares = label_shares(counts)
    np.testing.assert_array_equal(shares, st.shares)
    np.testing.assert_array_equal(above, st.above)
    ev = bm.demo_evidence(st.plan, fp.times, fp.poses, st.grid, shares)
    np.testing.assert_array_equal(ev, st.evidence)
    ref = bm.refine_stage(cfg, fp.model, shares, ev, above)[cfg.epsilon]
    np.testing.assert_array_equal(ref.assignment, st.refinement.assignment)


def test_frame_mask_is_inclusive():
    from rabrl_jax.experiments.pipeline.bag_map import frame_mask

    t = np.array([0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(frame_mask(t, 1.0, 2.0), [False, True, True, False])


def test_second_pass_features_by_range(small_run):
    """With a RangeFeatures, pass 2 also sums each label's ground pixels' superpixel
    features per range bin: checked pixel by pixel against classify."""
    from perception.range_features import RangeFeatures, range_bins
    from rabrl_jax.experiments.pipeline import bag_map as bm
    from rabrl_jax.experiments.pipeline.bag import BagOptions

    res, _ = small_run
    st = res.stages
    model = st.first.model
    rf = RangeFeatures.empty(model.n_labels, model.features.shape[1], (3.0, 6.0))
    counts, _, _, _ = bm.second_pass(
        st.source, BagOptions(), model, st.rays, st.grid, {0}, len(st.first.times), rf
    )
    np.testing.assert_array_equal(bm.label_shares(counts), st.shares)  # labels unchanged
    bins = range_bins(st.rays, rf.edges)
    want_n = np.zeros_like(rf.counts)
    want_s = np.zeros_like(rf.sums)
    for fr in st.source.frames():
        lab = model.classify(fr.image)
        _, seg, feats = model.label_frame(fr.image)
        ok = (bins >= 0) & (lab >= 0)
        np.add.at(want_n, (lab[ok], bins[ok]), 1.0)
        np.add.at(want_s, (lab[ok], bins[ok]), feats[seg[ok]])
    np.testing.assert_array_equal(rf.counts, want_n)
    np.testing.assert_allclose(rf.sums, want_s, rtol=1e-12)
    assert rf.counts.sum() > 0 and (rf.counts.sum(axis=0) > 0).sum() >= 2


def test_map_stage_compares_by_range_with_adopt_ranges(small_run):
    from dataclasses import replace

    from rabrl_jax.experiments.pipeline import bag_map as bm
    from rabrl_jax.experiments.pipeline.bag import BagOptions

    res, cfg = small_run
    st = res.stages
    ranged = replace(cfg, adopt_within=float("inf"), min_evidence=1.0, adopt_ranges=(4.0,))
    got, _, _ = bm.map_stage(st.source, BagOptions(), st.first, st.plan, st.grid,
                             st.rays.camera, ranged)  # fmt: skip
    assert got.by_range is not None and got.by_range.edges == (4.0,)
    opts = bm.refine_options(ranged, st.first.model, got.above, got.shares, got.by_range)
    assert callable(opts["prototype_distance"])
    assert "prototype_distance" not in bm.refine_options(ranged, st.first.model)
    assert st.by_range is None  # without adopt_ranges nothing is kept
    with pytest.raises(ValueError, match="adopt_ranges"):
        replace(cfg, adopt_ranges=(4.0, 2.0))
    assert "prototype_match" not in opts  # max_match is off by default
    matched = replace(ranged, max_match=3.0)
    mo = bm.refine_options(matched, st.first.model, got.above, got.shares, got.by_range)
    assert callable(mo["prototype_match"]) and mo["max_match"] == 3.0
    r = mo["prototype_match"](np.ones((1, st.first.model.n_labels)))
    assert r.shape == (st.first.model.n_labels, 1)
    with pytest.raises(ValueError, match="max_match"):
        replace(cfg, max_match=3.0)  # needs adopt_ranges
    with pytest.raises(ValueError, match="max_match"):
        replace(ranged, max_match=0.0)


def test_first_pass_gives_ussl_the_range_bins_with_ussl_ranges(small_run):
    from dataclasses import replace

    from perception.camera import ground_rays
    from rabrl_jax.experiments.pipeline.bag import BagOptions, first_pass, ussl_bins

    res, cfg = small_run
    st = res.stages
    camera = st.rays.camera
    ranged = replace(cfg, ussl_ranges=(2.0, 5.0))
    bins = ussl_bins(camera, ranged)
    sky = ~ground_rays(camera).valid
    assert bins.shape == sky.shape and set(np.unique(bins[sky])) == {3}
    assert bins[~sky].max() <= 2 and ussl_bins(camera, cfg) is None
    fp = first_pass(st.source, BagOptions(), ranged, lambda s: None, camera)
    m = fp.model
    np.testing.assert_array_equal(m.bins, bins)
    np.testing.assert_allclose(m.range_counts.sum(axis=1), m.sizes)
    assert st.first.model.bins is None and st.first.model.range_counts is None
    with pytest.raises(ValueError, match="camera"):
        ussl_bins(None, ranged)
    with pytest.raises(ValueError, match="ussl_ranges"):
        replace(cfg, ussl_ranges=(0.0, 2.0))
