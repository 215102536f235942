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
