"""The built-in village of the reward-learning experiment (§8), generated from a seed.

A semi-structured village on a grid of blocks separated by 3-cell asphalt roads. Terrains
(feature channels, in this order): ``grass``, ``asphalt``, ``mud``. Obstacles: buildings
(rectangles inside blocks), trees (single cells in parks) and parked vehicles (1 x 3 cells on
a road's edge lane).

- Training area: the first two block columns (grid columns ``[0, train_cols)``). It has no
  mud; its blocks are parks (grass with trees) or buildings with grass yards. A simulated
  demonstrator drives 3-5 demonstrations there: least-cost paths (scikit-image) under a hidden
  cost that strongly prefers asphalt (asphalt 1, grass 8) with small random per-cell deviations
  (a log-normal factor), between road cells on opposite sides or corners of a training block,
  so that the straight line crosses the block's grass.
- A column of building blocks separates the training area from the test area, so that the
  demonstrations pass no mud: fitting on the whole map and on the training area alone give the
  same posterior (a detour into mud would cost dozens of step costs).
- Test area: the three block columns after it. Test scenario ``T<k>`` has its start and goal on the
  middle lanes of the two roads left and right of a grass block whose middle is a mud
  band that reaches both roads: the short route crosses the mud; the road around the block is
  about 2.4 (T1, T3: the lower block row) or 3 (T2: the taller upper block row) times as long.
- Imperfect mapping (:func:`noisy_mdp`): a run sees the terrain labels with a few percent of
  the passable cells relabelled to another terrain and boundaries blurred (a Gaussian filter on
  the one-hot channels, renormalised). Obstacles are mapped exactly.

``generate(small=True)`` is a reduced village (smaller blocks) for tests.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp import GridMDP
from rabrl_jax.nav.planning import plan
from rabrl_jax.scenarios.types import Scenario, TestCase

__all__ = ["TERRAINS", "Village", "generate", "noisy_mdp", "GRASS", "ASPHALT", "MUD"]

TERRAINS = ("grass", "asphalt", "mud")
GRASS, ASPHALT, MUD = 0, 1, 2
OBSTACLE = -1

ROAD = 3
"""Road width in cells."""

HIDDEN_COST = {GRASS: 8.0, ASPHALT: 1.0, MUD: 20.0}
"""The simulated demonstrator's hidden cost per terrain (it strongly prefers asphalt)."""


@dataclasses.dataclass(frozen=True)
class _Layout:
    block_h: tuple[int, int]  # per block row: T1 and T3 sit in row 0, T2 in row 1
    block_w: int
    jitter: int
    num_demos: int
    resolution: float


_FULL = _Layout(block_h=(16, 24), block_w=12, jitter=1, num_demos=4, resolution=0.5)
_SMALL = _Layout(block_h=(10, 14), block_w=7, jitter=0, num_demos=3, resolution=0.5)


@dataclasses.dataclass(frozen=True, eq=False)
class Village:
    """A generated village.

    Attributes:
      scenario: the true map (features ``[H, W, 3]``, obstacles), the demonstrations, the test
        cases ``T1``-``T3`` and ``dangerous = "mud"``.
      labels: ``[H, W]`` int terrain labels (``-1`` obstacle).
      train_cols: the training area is grid columns ``[0, train_cols)``.
      seed: the generator seed.
      small: whether this is the reduced village.
    """

    scenario: Scenario
    labels: np.ndarray
    train_cols: int
    seed: int
    small: bool

    def training_mdp(self) -> GridMDP:
        """The training area (no mud) as its own :class:`GridMDP`; the demonstrations are valid
        on it unchanged (it starts at column 0)."""
        m = self.scenario.mdp
        return GridMDP(
            m.features_np[:, : self.train_cols],
            m.passable_np[:, : self.train_cols],
            m.connectivity,
            dtype=m.dtype,
            resolution=m.resolution,
            origin=m.origin,
        )


def _sizes(rng, n: int, base: int, jitter: int) -> list[int]:
    if jitter == 0:
        return [base] * n
    return [int(base + rng.integers(-jitter, jitter + 1)) for _ in range(n)]


def _offsets(sizes: list[int]) -> list[int]:
    """Start index of each block (a road of width ROAD before each, and one after the last)."""
    out, x = [], ROAD
    for s in sizes:
        out.append(x)
        x += s + ROAD
    return out


def _mud_patch(rng, h: int, w: int) -> np.ndarray:
    """A mud band across the middle of an ``h x w`` block, from one road to the other, with
    wobbly upper and lower edges and grass above and below it."""
    half = h / 2 - 3.0
    cc = np.arange(w)
    phase = rng.uniform(0, 2 * np.pi, 2)
    top = (h - 1) / 2 + half * (1.0 + 0.12 * np.sin(2 * np.pi * cc / w + phase[0]))
    bot = (h - 1) / 2 - half * (1.0 + 0.12 * np.sin(2 * np.pi * cc / w + phase[1]))
    rr = np.arange(h)[:, None]
    return (rr >= np.floor(bot)[None]) & (rr <= np.ceil(top)[None])


def generate(seed: int = 0, *, small: bool = False, dtype=jnp.float32) -> Village:
    """Generate the village (§8).

    Args:
      seed: seed of the numpy ``Generator`` that places blocks, obstacles, mud, demonstrations.
      small: the reduced village (for tests).
      dtype: dtype of the :class:`GridMDP`.

    Returns:
      :class:`Village`.
    """
    rng = np.random.default_rng(seed)
    lay = _SMALL if small else _FULL
    n_rows, n_train, n_test = 2, 2, 3
    n_cols = n_train + 1 + n_test  # one column of building blocks between training and tests
    hs = [_sizes(rng, 1, h, lay.jitter)[0] for h in lay.block_h]
    ws = _sizes(rng, n_cols, lay.block_w, lay.jitter)
    r0s, c0s = _offsets(hs), _offsets(ws)
    H = r0s[-1] + hs[-1] + ROAD
    W = c0s[-1] + ws[-1] + ROAD
    labels = np.full((H, W), ASPHALT, np.int64)
    obstacle = np.zeros((H, W), bool)
    train_cols = c0s[n_train]  # up to and including the road after the training blocks

    kinds = _block_kinds(rng, n_rows, n_train, n_test)
    tests = _fill_blocks(rng, kinds, labels, obstacle, r0s, c0s, hs, ws)
    _park_vehicles(rng, obstacle, tests, r0s, c0s, hs, ws, small)

    passable = ~obstacle
    feats = np.zeros((H, W, len(TERRAINS)))
    for t in range(len(TERRAINS)):
        feats[..., t] = (labels == t) & passable
    labels = np.where(passable, labels, OBSTACLE)

    demos = _demonstrations(rng, labels, passable, train_cols, r0s, c0s, hs, ws, lay)
    mdp = GridMDP(feats, passable, 8, dtype=dtype, resolution=lay.resolution)
    name = "village-small" if small else "village"
    scen = Scenario(name, TERRAINS, mdp, tuple(demos), tuple(tests), "mud")
    for i, d in enumerate(scen.demos):
        mdp.validate(d, i)
    return Village(scen, labels, train_cols, int(seed), bool(small))


def _block_kinds(rng, n_rows: int, n_train: int, n_test: int) -> dict:
    """``{(block row, block column): "park" | "building" | "mud"}``: in the training columns
    one park per row and buildings, then a column of buildings, then the test columns with
    test ``T_k``'s mud block in column ``n_train + 1 + k`` on alternating rows."""
    kinds = {}
    for i in range(n_rows):
        park = int(rng.integers(0, n_train))
        for j in range(n_train):
            kinds[i, j] = "park" if j == park else "building"
        kinds[i, n_train] = "building"  # the buffer column
    for k in range(n_test):
        j = n_train + 1 + k
        i_test = k % n_rows
        for i in range(n_rows):
            kinds[i, j] = "mud" if i == i_test else "building"
    return kinds


def _fill_blocks(rng, kinds, labels, obstacle, r0s, c0s, hs, ws) -> list[TestCase]:
    """Draw every block into ``labels`` and ``obstacle`` (in place): grass with a building,
    trees (parks) or a mud patch; returns the test cases, one across each mud block."""
    tests = []
    for (i, j), kind in kinds.items():
        r0, c0, h, w = r0s[i], c0s[j], hs[i], ws[j]
        labels[r0 : r0 + h, c0 : c0 + w] = GRASS
        if kind == "building":
            m = 2
            bh = int(rng.integers(max(h - 2 * m - 4, 2), h - 2 * m + 1))
            bw = int(rng.integers(max(w - 2 * m - 2, 2), w - 2 * m + 1))
            br = r0 + m + int(rng.integers(0, h - 2 * m - bh + 1))
            bc = c0 + m + int(rng.integers(0, w - 2 * m - bw + 1))
            obstacle[br : br + bh, bc : bc + bw] = True
        elif kind == "park":
            trees = rng.random((h - 2, w - 2)) < 0.04
            obstacle[r0 + 1 : r0 + h - 1, c0 + 1 : c0 + w - 1] |= trees
        else:  # mud
            mud = _mud_patch(rng, h, w)
            labels[r0 : r0 + h, c0 : c0 + w][mud] = MUD
            row = r0 + h // 2 + int(rng.integers(-(h // 8), h // 8 + 1))
            start = (row, c0 - ROAD + 1)  # middle lane of the road on the left
            goal = (row, c0 + w + 1)  # middle lane of the road on the right
            tests.append(TestCase(f"T{len(tests) + 1}", start, goal))
    return tests


def _park_vehicles(rng, obstacle, tests, r0s, c0s, hs, ws, small: bool) -> None:
    """Parked vehicles (in place): 1 x 3 cells on an edge lane of a road segment, away from
    the test cells."""
    n_rows, n_cols = len(hs), len(ws)
    keep_clear = [t.start for t in tests] + [t.goal for t in tests]
    n_vehicles = 2 + int(rng.integers(0, 3)) if small else 5 + int(rng.integers(0, 4))
    for _ in range(n_vehicles * 10):
        if n_vehicles == 0:
            break
        i = int(rng.integers(0, n_rows))
        j = int(rng.integers(0, n_cols))
        if rng.random() < 0.5:  # along a horizontal road (above block row i)
            r = r0s[i] - ROAD + (0 if rng.random() < 0.5 else ROAD - 1)
            c = c0s[j] + int(rng.integers(0, ws[j] - 2))
            cells = [(r, c + t) for t in range(3)]
        else:  # along a vertical road (left of block column j)
            c = c0s[j] - ROAD + (0 if rng.random() < 0.5 else ROAD - 1)
            r = r0s[i] + int(rng.integers(0, hs[i] - 2))
            cells = [(r + t, c) for t in range(3)]
        if any(abs(a - x) + abs(b - y) < 5 for a, b in cells for x, y in keep_clear):
            continue
        for a, b in cells:
            obstacle[a, b] = True
        n_vehicles -= 1


def _demonstrations(rng, labels, passable, train_cols, r0s, c0s, hs, ws, lay):
    """Demonstrations in the training area: least-cost paths under the hidden cost with a
    small random per-cell deviation, between road cells on opposite corners of a block (so
    that the straight line crosses the block)."""
    lab = labels[:, :train_cols]
    pas = passable[:, :train_cols]
    base = np.full(lab.shape, np.inf)
    for t, c in HIDDEN_COST.items():
        base[(lab == t) & pas] = c
    # candidate endpoints: middle lanes of the roads around the training blocks
    n_rows = len(r0s)
    pairs = []
    for i in range(n_rows):
        for j in range(2):
            top, left = r0s[i] - 2, c0s[j] - 2  # middle lane of the road above / left
            bottom, right = r0s[i] + hs[i] + 1, c0s[j] + ws[j] + 1
            pairs += [((top, left), (bottom, right)), ((bottom, left), (top, right))]
            pairs += [((top, left + 2 + ws[j] // 2), (bottom, left + 2 + ws[j] // 2))]
    order = rng.permutation(len(pairs))
    demos = []
    for k in order:
        if len(demos) == lay.num_demos:
            break
        a, b = pairs[k]
        if rng.random() < 0.5:
            a, b = b, a
        if not (pas[a] and pas[b]):
            continue
        noisy = base * np.exp(rng.normal(0.0, 0.15, base.shape))
        try:
            cells = plan(noisy, a, b)
        except ValueError:
            continue
        if len(cells) >= 2:
            demos.append(Demonstration(cells))
    if len(demos) < 3:  # pragma: no cover - layout guarantees enough pairs
        raise RuntimeError("could not place 3 demonstrations in the training area")
    return demos


def noisy_mdp(village: Village, rng, *, relabel: float = 0.03, blur: float = 0.7) -> GridMDP:
    """The village as seen by one run's imperfect mapping (§8).

    Args:
      village: the :class:`Village`.
      rng: a ``numpy.random.Generator`` (one per run).
      relabel: fraction of passable cells given another, uniformly drawn terrain label.
      blur: standard deviation (cells) of the Gaussian blur of the one-hot channels (0: none).

    Returns:
      A :class:`GridMDP` with the noisy features, the true obstacles and the village's
      resolution and origin.
    """
    from scipy.ndimage import gaussian_filter

    if not (0.0 <= relabel <= 1.0):
        raise ValueError(f"relabel must be in [0, 1], got {relabel!r}")
    if blur < 0:
        raise ValueError(f"blur must be >= 0, got {blur!r}")
    m = village.scenario.mdp
    pas = m.passable_np
    lab = village.labels.copy()
    D = len(TERRAINS)
    flip = (rng.random(lab.shape) < relabel) & pas
    shift = rng.integers(1, D, lab.shape)
    lab[flip] = (lab[flip] + shift[flip]) % D
    feats = np.zeros(lab.shape + (D,))
    for t in range(D):
        ch = ((lab == t) & pas).astype(np.float64)
        feats[..., t] = gaussian_filter(ch, blur, mode="nearest") if blur > 0 else ch
    s = feats.sum(-1, keepdims=True)
    feats = np.where(pas[..., None] & (s > 0), feats / np.where(s > 0, s, 1.0), 0.0)
    return GridMDP(
        feats, pas, m.connectivity, dtype=m.dtype, resolution=m.resolution, origin=m.origin
    )
