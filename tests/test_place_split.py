"""perception.place_split against plain loops (dilation, 8-connected components, the split)."""

import numpy as np
import pytest

from perception.evidence import traversal_evidence
from perception.place_split import near_region, route_mask, split_by_place


def _loop_route(demos, rows, cols):
    mask = [[False] * cols for _ in range(rows)]
    for d in demos:
        for r, c in d:
            if 0 <= r < rows and 0 <= c < cols:
                mask[r][c] = True
    return np.array(mask, bool)


def _loop_band(route, radius):
    rows, cols = route.shape
    band = np.zeros_like(route)
    for i in range(rows):
        for j in range(cols):
            for a in range(max(0, i - radius), min(rows, i + radius + 1)):
                for b in range(max(0, j - radius), min(cols, j + radius + 1)):
                    if route[a, b]:
                        band[i, j] = True
    return band


def _loop_near(label, band, min_share):
    if min_share is None:
        return band.copy()
    rows, cols = label.shape
    near = band.copy()
    seen = np.zeros(label.shape, bool)
    for i in range(rows):
        for j in range(cols):
            if seen[i, j] or label[i, j] < min_share:
                continue
            comp, stack = [], [(i, j)]
            seen[i, j] = True
            while stack:
                a, b = stack.pop()
                comp.append((a, b))
                for da in (-1, 0, 1):
                    for db in (-1, 0, 1):
                        x, y = a + da, b + db
                        if 0 <= x < rows and 0 <= y < cols and not seen[x, y]:
                            if label[x, y] >= min_share:
                                seen[x, y] = True
                                stack.append((x, y))
            if any(band[a, b] for a, b in comp):
                for a, b in comp:
                    near[a, b] = True
    return near


def _loop_split(shares, route, max_share, radius, min_share, eligible):
    band = _loop_band(route, radius)
    kept, extra, parent = [], [], []
    for m in range(shares.shape[0]):
        lab = shares[m]
        total = sum(float(v) for v in lab.ravel())
        on = sum(float(lab[i, j]) for i, j in zip(*np.nonzero(band)))
        near = _loop_near(lab, band, min_share)
        far_mass = sum(float(lab[i, j]) for i, j in zip(*np.nonzero(~near)) if lab[i, j] > 0)
        split = eligible[m] and total > 0 and 0 < on < max_share * total and far_mass > 0
        if split:
            kept.append(np.where(near, lab, 0.0))
            extra.append(np.where(near, 0.0, lab))
            parent.append(m)
        else:
            kept.append(lab.copy())
    return np.array(kept + extra), np.array(list(range(shares.shape[0])) + parent)


def _random_case(seed, m=6, rows=9, cols=11):
    rng = np.random.default_rng(seed)
    shares = rng.random((m, rows, cols)) * (rng.random((m, rows, cols)) < 0.5)
    for k in range(m):  # a blob per label somewhere, so some labels lie mostly off the route
        i, j = rng.integers(0, rows - 3), rng.integers(0, cols - 3)
        shares[k, i : i + 3, j : j + 3] += 2.0
    shares /= np.maximum(shares.sum(0, keepdims=True), 1e-12)
    demos = [
        np.stack([np.full(cols, rows // 2), np.arange(cols)], 1),
        np.array([[0, 0], [1, 1], [-1, 3], [2, 99]]),
    ]
    return shares, demos


def test_route_mask_matches_loop():
    shares, demos = _random_case(0)
    assert np.array_equal(route_mask(demos, shares.shape[1:]), _loop_route(demos, 9, 11))


@pytest.mark.parametrize("radius", [0, 1, 2])
@pytest.mark.parametrize("min_share", [None, 0.0, 0.2, 0.5])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_split_matches_loop(seed, radius, min_share):
    shares, demos = _random_case(seed)
    route = route_mask(demos, shares.shape[1:])
    eligible = np.arange(shares.shape[0]) % 3 != 1
    for max_share in (0.05, 0.3, 0.9):
        for elig in (None, eligible):
            e = np.ones(shares.shape[0], bool) if elig is None else elig
            got, par = split_by_place(shares, route, max_share, radius, min_share, elig)
            want, wpar = _loop_split(shares, route, max_share, radius, min_share, e)
            assert np.array_equal(par, wpar)
            np.testing.assert_allclose(got, want, rtol=0, atol=0)


def test_near_region_matches_loop():
    shares, demos = _random_case(4)
    band = _loop_band(route_mask(demos, shares.shape[1:]), 1)
    for m in range(shares.shape[0]):
        for t in (None, 0.1, 0.4):
            assert np.array_equal(near_region(shares[m], band, t), _loop_near(shares[m], band, t))


def test_split_keeps_mass_and_moves_no_evidence():
    shares, demos = _random_case(5)
    route = route_mask(demos, shares.shape[1:])
    got, par = split_by_place(shares, route, 0.5, 1)
    assert got.shape[0] > shares.shape[0]  # the case splits something
    back = np.zeros_like(shares)
    np.add.at(back, par, got)
    np.testing.assert_allclose(back, shares, atol=1e-15)
    ev = traversal_evidence(got, demos[:1] * 2, [0, 1])
    ev0 = traversal_evidence(shares, demos[:1] * 2, [0, 1])
    assert np.all(ev[shares.shape[0] :] == 0)
    np.testing.assert_allclose(ev[: shares.shape[0]], ev0, atol=1e-12)


def test_nothing_to_split_returns_same():
    shares, demos = _random_case(6)
    route = route_mask(demos, shares.shape[1:])
    got, par = split_by_place(shares, route, 0.5, 1, eligible=np.zeros(6, bool))
    assert np.array_equal(got, shares) and np.array_equal(par, np.arange(6))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(max_route_share=0.0), "max_route_share"),
        (dict(max_route_share=1.0), "max_route_share"),
        (dict(radius=-1), "radius"),
        (dict(radius=1.5), "radius"),
        (dict(min_share=2.0), "min_share"),
        (dict(eligible=np.ones(3, bool)), "eligible"),
    ],
)
def test_bad_options_refused(kw, match):
    shares, demos = _random_case(7)
    route = route_mask(demos, shares.shape[1:])
    with pytest.raises(ValueError, match=match):
        split_by_place(shares, route, **kw)


def test_bad_inputs_refused():
    shares, demos = _random_case(8)
    route = route_mask(demos, shares.shape[1:])
    with pytest.raises(ValueError, match="shares"):
        split_by_place(shares[0], route)
    bad = shares.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="shares"):
        split_by_place(bad, route)
    with pytest.raises(ValueError, match="route"):
        split_by_place(shares, route.astype(float))
    with pytest.raises(ValueError, match="route"):
        split_by_place(shares, route[:-1])
    with pytest.raises(ValueError, match="demonstration"):
        route_mask([np.zeros((3, 3), int)], (4, 4))
    with pytest.raises(ValueError, match="shape"):
        route_mask([], (0, 4))


def test_connected_part_stays_with_the_route():
    # one label: a trace on the route row, a blob touching it and a separate blob
    shares = np.zeros((2, 7, 12))
    shares[0, 3, 0:2] = 0.5  # on the route
    shares[0, 4:6, 0:3] = 1.0  # touches the route's band, connected to the trace
    shares[0, 0:2, 8:12] = 1.0  # far and separate
    shares[1, 3, 2:] = 1.0  # the rest of the route row: all on the route, never split
    route = route_mask([np.stack([np.full(12, 3), np.arange(12)], 1)], (7, 12))
    band, par = split_by_place(shares, route, 0.5, 1)
    comp, par2 = split_by_place(shares, route, 0.5, 1, min_share=0.25)
    assert np.array_equal(par, [0, 1, 0]) and np.array_equal(par2, [0, 1, 0])
    assert band[2].sum() == 8.0 + 3.0  # band mode: all beyond one cell of the route (row 5 too)
    assert comp[2].sum() == 8.0  # component mode: only the separate blob
    assert np.all(comp[2, 0:2, 8:12] == 1.0)
