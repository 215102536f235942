"""Grid MDP and the maximum-entropy demonstrator model (docs/method.md sections 1-2).

The world is an ``[H, W]`` grid of cells with terrain features ``phi [H, W, D]``
(channels last) and a ``passable [H, W]`` mask. Moves go to the 4 or 8
neighbouring cells; a move that leaves the grid or enters an impassable cell is
unavailable (masked out). The demonstrator is Boltzmann-rational under maximum
causal entropy IRL (3.6)-(3.9); for a goal ``g`` the soft values solve (§2)

.. math::

    Q(s, a) = r(s) + \\gamma\\, \\mathbb{E}[V(s')], \\qquad
    V(s) = \\log\\sum_a \\exp Q(s, a) \\ (s \\ne g), \\qquad V(g) = 0,

with ``r(s) = beta * w . phi(s) - c`` and ``gamma = 1`` by default.

Everything runs in log space. Unreachable cells carry a large negative finite
stand-in (:data:`NEG`) inside the solver, so that no ``-inf - -inf`` NaN can
arise, and are reported as ``-inf`` to users. The kernels are written for one
reward map and batched with ``vmap`` by :mod:`rabrl_jax.engine.posterior`.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.mdp.solver import (
    SolverOptions,
    bfs_distances,
    entry_for,
    goal_reach_host,
    reach_graph,
)
from rabrl_jax.engine.mdp.spec import Dynamics, SolveSpec
from rabrl_jax.engine.validation import bool_mask, check_resolution

LINE_TORTUOSITY = 4.0
LINE_MIN_PATH = 100
REACH_MEMO = 16
"""Goal sets whose breadth-first searches a map keeps (:meth:`GridMDP.goal_reach`)."""
"""``method="auto"`` picks the line solver (mazes, corridors) for deterministic undiscounted moves
when the map's longest shortest path (estimated once per map, :attr:`GridMDP.longest_path`) is at
least ``max(LINE_MIN_PATH, LINE_TORTUOSITY * min(H, W))`` moves, the Jacobi solver otherwise."""

MOVES_8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
MOVES_4 = ((-1, 0), (0, -1), (0, 1), (1, 0))


def moves(connectivity: int) -> tuple[tuple[int, int], ...]:
    """The action set: ``(d_row, d_col)`` offsets for 4- or 8-connected grids (§1)."""
    if connectivity == 8:
        return MOVES_8
    if connectivity == 4:
        return MOVES_4
    raise ValueError(f"connectivity must be 4 or 8, got {connectivity!r}")


class GridMDP:
    """An ``H x W`` grid world with terrain features (§1).

    Args:
      features: ``[H, W, D]`` array of terrain features (channels last, as images). Fractional
        and multi-hot values are allowed; an all-zero cell has no known terrain. Must be finite.
      passable: ``[H, W]`` bool mask; ``None`` means every cell is passable.
      connectivity: 8 (default) or 4 neighbouring moves.
      slip: probability that a move slips to a uniformly chosen *other* available move
        (§1), in ``[0, 1)``; 0 (default) is deterministic.
      dtype: ``float32`` (default) or ``float64`` (needs ``jax.config.update("jax_enable_x64",
        True)``).
      resolution: metres per cell (used for pose conversion and path lengths).
      origin: ``(x, y)`` in metres of the lower-left corner of cell ``(0, 0)``. Grid rows grow
        with ``y`` and columns with ``x``.

    Raises:
      ValueError: on a wrong rank or shape, non-finite features, a bad connectivity or slip.
    """

    def __init__(
        self,
        features,
        passable=None,
        connectivity: int = 8,
        *,
        slip: float = 0.0,
        dtype=jnp.float32,
        resolution: float = 1.0,
        origin=(0.0, 0.0),
    ):
        feats = np.asarray(features)
        if feats.ndim != 3:
            raise ValueError(
                f"features must have shape [H, W, D] (rank 3), got shape {feats.shape}"
            )
        if not np.issubdtype(feats.dtype, np.number) and feats.dtype != np.bool_:
            raise TypeError(f"features must be numeric, got dtype {feats.dtype}")
        if min(feats.shape) < 1:
            raise ValueError(f"features must be non-empty, got shape {feats.shape}")
        feats = feats.astype(np.float64)
        if not np.all(np.isfinite(feats)):
            bad = np.argwhere(~np.isfinite(feats))[0]
            raise ValueError(
                f"features contain NaN or inf (first at row {bad[0]}, col {bad[1]}, "
                f"feature {bad[2]})"
            )
        H, W, _ = feats.shape
        if passable is None:
            pas = np.ones((H, W), dtype=bool)
        else:
            pas = np.asarray(passable)
            if pas.shape != (H, W):
                raise ValueError(
                    f"passable must have shape [H, W] = {(H, W)} like features, got {pas.shape}"
                )
            pas = bool_mask(pas, "passable")
        if not pas.any():
            raise ValueError("passable has no passable cell")
        self._offsets = moves(connectivity)
        if not (0.0 <= float(slip) < 1.0) or not math.isfinite(float(slip)):
            raise ValueError(f"slip must be in [0, 1), got {slip!r}")
        dtype = jnp.dtype(dtype)
        if dtype not in (jnp.dtype(jnp.float32), jnp.dtype(jnp.float64)):
            raise ValueError(f"dtype must be float32 or float64, got {dtype}")
        if dtype == jnp.float64 and not jax.config.jax_enable_x64:
            raise ValueError(
                "dtype float64 needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) "
                "before building the GridMDP"
            )
        check_resolution(resolution)
        origin = tuple(float(v) for v in origin)
        if len(origin) != 2 or not all(math.isfinite(v) for v in origin):
            raise ValueError(f"origin must be a finite (x, y) pair, got {origin!r}")
        self.features_np = feats
        self.passable_np = pas
        self.connectivity = int(connectivity)
        self.slip = float(slip)
        self.dtype = dtype
        self.resolution = float(resolution)
        self.origin = origin
        avail = available_moves(pas, self._offsets)
        self._longest = None
        self._solve_dynamics = None
        self._reach_graph = None
        self._reach_memo = {}
        self._reach_on_device = {}
        self.dynamics = Dynamics(
            features=device_array(feats, dtype),
            passable=device_array(pas),
            available=device_array(avail),
            num_available=device_array(avail.sum(0), np.int32),
        )

    @property
    def bucket_shape(self) -> tuple[int, int]:
        """``(bucket(H), bucket(W))``: the shape the solvers run on (:func:`bucket`)."""
        H, W = self.shape
        return bucket(H), bucket(W)

    @property
    def solve_dynamics(self) -> Dynamics:
        """:attr:`dynamics` padded to :attr:`bucket_shape` at the bottom and right with
        impassable, featureless cells (no move enters or leaves them), so that maps of nearby
        sizes share compiled programs. Cell indices are unchanged; the solves on the real cells
        are those of the unpadded map (padding cells are unreachable: ``NEG`` values, zero
        visitation), and results are cropped to :attr:`shape`."""
        if self._solve_dynamics is None:
            H, W = self.shape
            Hb, Wb = self.bucket_shape
            if (Hb, Wb) == (H, W):
                self._solve_dynamics = self.dynamics
            else:
                pad = ((0, Hb - H), (0, Wb - W))
                pas = np.pad(self.passable_np, pad)
                avail = available_moves(pas, self._offsets)
                self._solve_dynamics = Dynamics(
                    features=device_array(np.pad(self.features_np, pad + ((0, 0),)), self.dtype),
                    passable=device_array(pas),
                    available=device_array(avail),
                    num_available=device_array(avail.sum(0), np.int32),
                )
        return self._solve_dynamics

    def goal_reach(self, goals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The breadth-first search of every goal on :attr:`solve_dynamics`, on the host:
        ``(reachable [G, Hb, Wb] bool, distance [G, Hb, Wb] int32, longest shortest path [G]
        int32)`` (:func:`~rabrl_jax.engine.mdp.solver.goal_reach_host`; the move graph is
        built once per map, and the searches of the last :data:`REACH_MEMO` goal sets are
        kept, read-only, for later solves towards the same goals).

        Args:
          goals: ``[G, 2]`` goal cells.
        """
        key = np.asarray(goals, np.int64).tobytes()
        return bounded_memo(self._reach_memo, key, REACH_MEMO, lambda: self._goal_reach(goals))

    def _goal_reach(self, goals) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`goal_reach` without the memo."""
        if self._reach_graph is None:
            avail = np.asarray(self.solve_dynamics.available)
            self._reach_graph = reach_graph(avail, self._offsets)
        out = goal_reach_host(goals, self._reach_graph, self.bucket_shape)
        for a in out:
            a.flags.writeable = False  # shared by later calls with the same goals
        return out

    def goal_reach_on_device(self, goals) -> tuple[jax.Array, jax.Array, jax.Array]:
        """:meth:`goal_reach` as device arrays (transferred once per goal set and kept, for the
        last :data:`REACH_MEMO` goal sets)."""
        key = np.asarray(goals, np.int64).tobytes()
        memo = self._reach_on_device
        return bounded_memo(memo, key, REACH_MEMO, lambda: device_arrays(*self.goal_reach(goals)))

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)``."""
        return self.passable_np.shape

    @property
    def num_features(self) -> int:
        """``D``."""
        return self.features_np.shape[-1]

    @property
    def offsets(self) -> tuple[tuple[int, int], ...]:
        """The action offsets ``(d_row, d_col)``, ``A`` of them."""
        return self._offsets

    @property
    def num_actions(self) -> int:
        """``A``: 4 or 8."""
        return len(self._offsets)

    @property
    def longest_path(self) -> int:
        """Estimated longest shortest path between passable cells, in moves (a double sweep of
        breadth-first searches, computed once per map; used by ``method="auto"``)."""
        if self._longest is None:
            self._longest = _longest_path(self.passable_np, self._offsets)
        return self._longest

    def __repr__(self) -> str:
        H, W = self.shape
        return (
            f"GridMDP(H={H}, W={W}, D={self.num_features}, connectivity={self.connectivity}, "
            f"slip={self.slip}, dtype={self.dtype.name})"
        )

    def static(self, options: SolverOptions | None = None) -> SolveSpec:
        """The hashable solver description for ``options`` (``None``: the defaults)."""
        options = SolverOptions() if options is None else options
        if not isinstance(options, SolverOptions):
            raise TypeError(f"options must be SolverOptions, got {type(options).__name__}")
        H, W = self.shape
        fixed = options.max_iters is not None
        max_iters = options.max_iters or (10 * (H + W) + 500)
        method = options.method
        if method == "auto" and self.slip == 0.0 and float(options.discount) == 1.0:
            long = self.longest_path >= max(LINE_MIN_PATH, LINE_TORTUOSITY * min(H, W))
            method = "line" if long else "jacobi"
        tol = options.tol
        if tol is None:
            tol = entry_for(method, self.slip, float(options.discount)).tol[
                int(self.dtype == jnp.float64)
            ]
        return SolveSpec(
            self._offsets,
            self.slip,
            float(options.discount),
            options.horizon,
            float(tol),
            int(max_iters),
            method,
            0.0 if fixed else float(options.cap_factor),
        )

    def solve_spec(self, st: SolveSpec) -> SolveSpec:
        """``st`` as the solvers run it on :attr:`solve_dynamics`: with the cap derived from the
        map (``cap_factor > 0``), ``max_iters`` (then only the forward pass's cap, ``4 *
        max_iters`` steps) is taken from :attr:`bucket_shape`, so that one static value serves
        a bucket."""
        if st.cap_factor <= 0.0:
            return st
        Hb, Wb = self.bucket_shape
        return st._replace(max_iters=10 * (Hb + Wb) + 500)

    def action_index(self, step) -> int:
        """Index of the move ``(d_row, d_col)``, or ``-1`` if it is not a move of this grid."""
        try:
            return self._offsets.index(tuple(int(v) for v in step))
        except ValueError:
            return -1

    def step_actions(self, cells: np.ndarray) -> np.ndarray:
        """``[T-1]`` int32 index of the move of each step of ``cells`` ``[T, 2]``
        (:meth:`action_index` of every step at once), ``-1`` where a step is not a move."""
        steps = np.diff(np.asarray(cells, np.int64), axis=0)
        table = _move_table(self._offsets)
        reach = table.shape[0] // 2
        inside = np.all(np.abs(steps) <= reach, axis=1)
        idx = np.where(inside[:, None], steps + reach, 0)
        return np.where(inside, table[idx[:, 0], idx[:, 1]], -1).astype(np.int32)

    def validate(self, demo: Demonstration, index: int = 0) -> None:
        """Check that ``demo`` is a valid path on this grid (§1).

        Raises:
          ValueError: naming demonstration ``index`` and the offending step when a cell is off
            the grid, impassable, or a step is not a move under this connectivity.
        """
        cells = demo.cells
        H, W = self.shape
        name = f"demonstration {index}"
        off = (cells[:, 0] < 0) | (cells[:, 0] >= H) | (cells[:, 1] < 0) | (cells[:, 1] >= W)
        if off.any():
            t = int(np.argmax(off))
            raise ValueError(f"{name}: cell {t} {_cell(cells, t)} is off the {H}x{W} map")
        blocked = ~self.passable_np[cells[:, 0], cells[:, 1]]
        if blocked.any():
            t = int(np.argmax(blocked))
            raise ValueError(f"{name}: cell {t} {_cell(cells, t)} is impassable (an obstacle)")
        bad = self.step_actions(cells) < 0
        if bad.any():
            t = int(np.argmax(bad))
            if np.array_equal(cells[t], cells[t + 1]):
                raise ValueError(
                    f"{name}: cell {t + 1} {_cell(cells, t + 1)} repeats cell {t}: a "
                    "demonstration moves at every step (drop the repeat, e.g. a stop)"
                )
            raise ValueError(
                f"{name}: step {t} from {_cell(cells, t)} to {_cell(cells, t + 1)} is not a "
                f"move to a neighbour under {self.connectivity}-connectivity"
            )

    def demo_actions(self, demo: Demonstration) -> np.ndarray:
        """``[T-1]`` action indices of a validated demonstration."""
        return self.step_actions(demo.cells)

    def reward_map(self, weights, *, beta, step_cost) -> jax.Array:
        """``r(s) = beta * w . phi(s) - c`` as an ``[H, W]`` map (§2, (3.4))."""
        w = jnp.asarray(weights, self.dtype)
        _assert_shape(w, (self.num_features,), "weights")
        return reward_map(self.dynamics.features, beta * w, step_cost)


def device_array(x, dtype=None) -> jax.Array:
    """``x`` on the default device as ``dtype``, converted on the host (``jnp.asarray`` of a
    host array compiles a small program for every new shape)."""
    with jax.ensure_compile_time_eval():  # a concrete array even when called inside a trace
        return jax.device_put(np.asarray(x, dtype))


def bounded_memo(memo: dict, key, size: int, make):
    """``memo[key]``, made by ``make()`` when missing; the memo keeps the last ``size`` keys
    it made (the oldest made is dropped first)."""
    if key not in memo:
        if len(memo) >= size:
            memo.pop(next(iter(memo)))
        memo[key] = make()
    return memo[key]


@functools.lru_cache(maxsize=8)
def _move_table(offsets: tuple[tuple[int, int], ...]) -> np.ndarray:
    """``[2r + 1, 2r + 1]`` move index of each step ``(dr, dc)`` at ``[dr + r, dc + r]``
    (``-1``: not a move), ``r`` the longest offset (read-only)."""
    r = max(max(abs(dr), abs(dc)) for dr, dc in offsets)
    table = np.full((2 * r + 1, 2 * r + 1), -1, np.int32)
    for a, (dr, dc) in enumerate(offsets):
        table[dr + r, dc + r] = a
    table.flags.writeable = False
    return table


def _cell(cells: np.ndarray, t: int) -> tuple[int, ...]:
    """Cell ``t`` of ``cells`` as plain ints (for messages)."""
    return tuple(int(v) for v in cells[t])


def device_arrays(*xs) -> tuple[jax.Array, ...]:
    """Host arrays ``xs`` on the default device, in one transfer (as :func:`device_array`)."""
    with jax.ensure_compile_time_eval():
        return tuple(jax.device_put([np.asarray(x) for x in xs]))


def bucket(n: int) -> int:
    """The smallest size ``>= n`` of the form ``2^k`` or ``3 * 2^k``: 1, 2, 3, 4, 6, 8, 12, 16,
    24, 32, 48, 64, 96, 128, ... (at most 1.5x ``n``). Map sides, demonstration lengths and goal
    counts are padded to it, so that a compiled program serves every size in its bucket."""
    n = max(int(n), 1)
    if n <= 4:
        return n
    p = 1 << (n - 1).bit_length()
    return 3 * p // 4 if 3 * p // 4 >= n else p


def move_edges(passable: np.ndarray, offsets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The moves between passable cells as a directed edge list over flat cell ids
    (``row * W + col``): ``(tail [E], head [E], move [E])``, ``move`` the index in ``offsets``;
    grouped by move, in row-major order within each."""
    H, W = passable.shape
    ids = np.arange(H * W).reshape(H, W)
    tails, heads, kinds = [], [], []
    for a, (dr, dc) in enumerate(offsets):
        r0, r1 = max(0, -dr), min(H, H - dr)
        c0, c1 = max(0, -dc), min(W, W - dc)
        ok = passable[r0:r1, c0:c1] & passable[r0 + dr : r1 + dr, c0 + dc : c1 + dc]
        tails.append(ids[r0:r1, c0:c1][ok])
        heads.append(ids[r0 + dr : r1 + dr, c0 + dc : c1 + dc][ok])
        kinds.append(np.full(int(ok.sum()), a))
    return np.concatenate(tails), np.concatenate(heads), np.concatenate(kinds)


def _longest_path(passable: np.ndarray, offsets) -> int:
    """Double-sweep estimate of the move graph's diameter: the eccentricity of the cell farthest
    from the first passable cell (a lower bound, exact on trees such as mazes)."""
    n = passable.size
    if not passable.any() or n > 1 << 20:  # beyond a million cells: not estimated (Jacobi)
        return 0
    graph = reach_graph(available_moves(passable, offsets), offsets)  # symmetric moves
    start = int(np.flatnonzero(passable.ravel())[0])
    for _ in range(2):
        source = np.zeros((1, passable.size), bool)
        source[0, start] = True
        d = bfs_distances(graph, source.reshape((1,) + passable.shape)).ravel()  # -1: none
        start = int(np.argmax(d))
    return int(d.max())


def available_moves(passable: np.ndarray, offsets) -> np.ndarray:
    """``[A, H, W]`` bool: move ``a`` from cell ``s`` stays on the grid and enters a passable
    cell, and ``s`` itself is passable (§1)."""
    H, W = passable.shape
    padded = np.zeros((H + 2, W + 2), bool)
    padded[1:-1, 1:-1] = passable
    out = np.stack([padded[1 + dr : 1 + dr + H, 1 + dc : 1 + dc + W] for dr, dc in offsets])
    return out & passable[None]


def reward_map(features: jax.Array, theta: jax.Array, step_cost) -> jax.Array:
    """``r(s) = theta . phi(s) - c`` with ``theta = beta * w``.

    Args:
      features: ``[H, W, D]``.
      theta: ``[D]`` scaled weights ``beta * w``.
      step_cost: scalar ``c``.

    Returns:
      ``[H, W]`` reward map.
    """
    _assert_shape(features, (None, None, None), "features")
    _assert_shape(theta, (features.shape[-1],), "theta")
    # an explicit multiply-add over D (D is small) beats a dot on CPU for [H, W, D] @ [D]
    r = features[..., 0] * theta[0]
    for i in range(1, features.shape[-1]):
        r = r + features[..., i] * theta[i]
    return r - jnp.asarray(step_cost, features.dtype)


def _assert_shape(x, shape: tuple, name: str) -> None:
    """A trace-time check: ``x`` has ``len(shape)`` axes, each as given (``None``: any)."""
    got = tuple(x.shape) if hasattr(x, "shape") else np.shape(x)
    if len(got) != len(shape) or any(
        s is not None and g != s for g, s in zip(got, shape, strict=True)
    ):
        raise AssertionError(f"{name} has shape {got}, expected {shape}")


def goal_masks(goals: jax.Array, shape) -> jax.Array:
    """``[G, H, W]`` one-hot goal masks."""
    H, W = shape
    rows = jnp.arange(H)[None, :, None]
    cols = jnp.arange(W)[None, None, :]
    return (rows == goals[:, 0, None, None]) & (cols == goals[:, 1, None, None])
