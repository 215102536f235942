"""Component clustering of the global labels: history_cut and cluster_components."""

from __future__ import annotations

import numpy as np
import pytest

from perception.ussl import USSLConfig, cluster_components, history_cut


def _history_cut_loop(heights, history, z):
    hist = [float(v) for v in history]
    for i, h in enumerate(heights):
        m = sum(hist) / len(hist)
        sd = np.sqrt(sum((v - m) ** 2 for v in hist) / len(hist))
        if h > m + z * sd:
            return i
        hist.append(float(h))
    return len(heights)


def _cluster_loop(f, w, comp, z, scale):
    """Plain-loop reference: prototypes, nearest neighbours, average linkage, the cut."""
    labs = sorted(set(comp.tolist()))
    proto = []
    for c in labs:
        idx = [i for i in range(len(comp)) if comp[i] == c]
        proto.append(sum(w[i] * f[i] for i in idx) / sum(w[i] for i in idx))

    def d(a, b):
        return np.sqrt(sum(s * (x - y) ** 2 for s, x, y in zip(scale, a, b, strict=True)))

    n = len(proto)
    nn = [min(d(proto[i], proto[j]) for j in range(n) if j != i) for i in range(n)]
    groups = [[i] for i in range(n)]
    merges = []
    while len(groups) > 1:
        best = None
        for a in range(len(groups)):
            for b in range(a + 1, len(groups)):
                h = np.mean([d(proto[i], proto[j]) for i in groups[a] for j in groups[b]])
                if best is None or h < best[0]:
                    best = (h, a, b)
        h, a, b = best
        merges.append((h, groups[a], groups[b]))
        groups = [g for k, g in enumerate(groups) if k not in (a, b)] + [groups[a] + groups[b]]
    keep = _history_cut_loop([m[0] for m in merges], nn, z)
    group = list(range(n))
    for _, ga, gb in merges[:keep]:
        target = group[ga[0]]
        for i in ga + gb:
            group[i] = target
    return np.asarray([group[labs.index(c)] for c in comp])


def _same_partition(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return all(
        len(set(b[a == v].tolist())) == 1 and len(set(a[b == b[a == v][0]].tolist())) == 1
        for v in np.unique(a)
    )


@pytest.mark.parametrize("z", [0.0, 1.0, 3.0])
def test_history_cut_against_a_loop(z):
    rng = np.random.default_rng(int(z * 10))
    h = np.sort(np.concatenate([rng.random(12), 3 + rng.random(3)]))
    init = rng.random(8)
    assert history_cut(h, init, z) == _history_cut_loop(h, init, z)
    assert history_cut(h, init, 1e9) == len(h) and history_cut(h[:0], init, z) == 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cluster_components_against_a_loop(seed):
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0, 0.0], [6.0, 0.0, 2.0], [0.0, 7.0, 0.0]])
    q = 40
    blob = rng.integers(0, 3, q)
    f = centres[blob] + rng.normal(0, 0.6, (q, 3))
    w = rng.integers(1, 30, q).astype(float)
    comp = rng.permutation(q) % 16  # 16 components of 2-3 local models, some mixed
    scale = np.array([1.0, 0.5, 2.0])
    for z in (1.0, 3.0):
        got = cluster_components(f, w, comp, z, scale)
        want = _cluster_loop(f, w, comp, z, scale)
        assert _same_partition(got, want), (z, got, want)
        assert got.min() == 0 and set(got.tolist()) == set(range(got.max() + 1))


def test_cluster_components_three_blobs_and_the_cap():
    # blobs in 20 dimensions (as features are: nearest-neighbour distances near the
    # within-blob ones)
    rng = np.random.default_rng(3)
    centres = np.zeros((3, 20))
    centres[1, 0] = centres[2, 1] = 10.0
    blob = np.repeat([0, 1, 2], 30)
    f = centres[blob] + rng.normal(0, 0.5, (90, 20))
    comp = np.arange(90)  # every local model its own component
    w = np.ones(90)
    got = cluster_components(f, w, comp, 3.0)
    assert all(len(set(blob[got == g].tolist())) == 1 for g in np.unique(got))  # none mixed
    assert np.sort(np.bincount(got))[-3:].sum() >= 85  # a few outliers stay on their own
    # only the 30 largest are clustered: the others join the nearest clustered prototype
    w = np.where(np.arange(90) % 3 == 0, 5.0, 1.0)  # the 30 largest: ten per blob
    capped = cluster_components(f, w, comp, 3.0, max_items=30)
    assert _same_partition(capped, blob)
    with pytest.raises(ValueError, match="max_items"):
        cluster_components(f, w, comp, 3.0, max_items=1)
    with pytest.raises(ValueError, match="scale"):
        cluster_components(f, w, comp, 3.0, scale=np.ones(3))  # F = 20
    with pytest.raises(ValueError, match="cluster_z"):
        USSLConfig(cluster_z=-1.0)


def test_block_scaled_column_weights_give_its_distance():
    from perception.ussl import BlockScaled, ColourTextureFeatures

    ext = ColourTextureFeatures()
    s = BlockScaled(ext, ((0, 3), (5, 9)), (0.5, 2.0))
    w = s.column_weights()
    assert w.shape == (ext.dim,) and w[3:5].sum() == 0 and w[9:].sum() == 0
    assert w[0] == pytest.approx(1 / (2 * 0.5)) and w[5] == pytest.approx(1 / (2 * 2.0))
    rng = np.random.default_rng(0)
    x, y = rng.random(ext.dim), rng.random(ext.dim)
    assert float(s.distance(x, y)) == pytest.approx(np.sqrt((w * (x - y) ** 2).sum()))
