"""benchmarks/perception_suite.py: the held-out groups partition the suite, in order."""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_perception_drives as bpd  # noqa: E402
import perception_drives as pd  # noqa: E402
import perception_suite as ps  # noqa: E402


def test_groups_partition_the_suite_in_order():
    joined = [s.name for g in bpd.GROUPS.values() for s in g]
    assert joined == [s.name for s in ps.SUITE]
    assert len(set(joined)) == len(joined)
    assert [s.name for s in ps.NINTH] == [s.name for s in ps.SUITE[45:51]]
    assert [s.name for s in ps.TENTH] == [s.name for s in ps.SUITE[51:57]]


def test_every_terrain_has_a_material_and_texture_name():
    for spec in ps.SUITE:
        for seg in spec.segments:
            for name in (seg.under, seg.left, seg.right):
                assert name in pd.MATERIALS, (spec.name, name)


def test_ninth_set_terrains_are_new():
    earlier = {n for s in ps.SUITE[:45] for g in s.segments for n in (g.under, g.left, g.right)}
    ninth = {n for s in ps.NINTH for g in s.segments for n in (g.under, g.left, g.right)}
    assert {"setts", "screed", "stubble", "turf", "bracken", "mud"} <= ninth - earlier


def _terrains(drives) -> set[str]:
    return {n for s in drives for g in s.segments for n in (g.under, g.left, g.right)}


def test_tenth_set_terrains_are_new_and_some_never_driven():
    new = _terrains(ps.TENTH) - _terrains(ps.SUITE[:51])
    assert {"scree", "peat", "rushes", "quarry tiles", "fern", "cinder", "boards"} <= new
    never = [_terrains([s]) - {g.under for g in s.segments} for s in ps.TENTH]
    assert sum(bool(n) for n in never) >= 3


def test_bench_max_match_option():
    from types import SimpleNamespace

    names = ("ussl", "purity", "adopt_within", "adopt_mapped", "adopt_z", "fine_span")
    args = SimpleNamespace(**dict.fromkeys(names + ("max_above", "min_colocated", "ussl_ranges")))
    assert bpd._config(SimpleNamespace(**vars(args), max_match=None)).max_match is None
    assert bpd._config(SimpleNamespace(**vars(args), max_match="2.5")).max_match == 2.5
    assert bpd._config(SimpleNamespace(**vars(args), max_match="none")).max_match is None
