"""Grid MDP and the maximum-entropy demonstrator model (SPEC.md sections 1-2).

The world is an ``[H, W]`` grid of cells with terrain features ``phi [H, W, D]``
(channels last) and a ``passable [H, W]`` mask. Moves go to the 4 or 8
neighbouring cells; a move that leaves the grid or enters an impassable cell is
unavailable (masked out). The demonstrator is Boltzmann-rational under maximum
causal entropy IRL (3.6)-(3.9); for a goal ``g`` the soft values solve (SPEC 2)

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

import dataclasses
import functools
import math
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np

from rabrl_jax.engine.demonstrations import Demonstration
from rabrl_jax.engine.validation import check_beta, check_step_cost, check_weights

NEG = -1e30
"""Finite stand-in for ``-inf`` inside the solver (unreachable cells, unavailable moves)."""

_REACH = NEG / 2  # a value below this is unreachable

MOVES_8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
MOVES_4 = ((-1, 0), (0, -1), (0, 1), (1, 0))


def moves(connectivity: int) -> tuple[tuple[int, int], ...]:
    """The action set: ``(d_row, d_col)`` offsets for 4- or 8-connected grids (SPEC 1)."""
    if connectivity == 8:
        return MOVES_8
    if connectivity == 4:
        return MOVES_4
    raise ValueError(f"connectivity must be 4 or 8, got {connectivity!r}")


@dataclasses.dataclass(frozen=True)
class SolverOptions:
    """Static options of soft value iteration (SPEC 2). Hashable: used as a jit static argument.

    Attributes:
      discount: ``gamma`` in ``(0, 1]``. ``1`` (default) is the goal-conditioned undiscounted
        model of SPEC 2. With ``gamma < 1`` value iteration converges for any step cost, but
        with positive rewards the demonstrator prefers wandering to reaching the goal, which
        makes demonstrations that do reach it look unlikely.
      horizon: ``None`` (default) iterates to ``tol``. An integer ``T`` runs exactly ``T``
        backward sweeps from ``V = -inf`` except ``V(g) = 0`` (Ziebart's original finite
        backward pass) and uses the resulting stationary policy; cells more than ``T`` steps
        from the goal are unreachable, so long demonstrations can become impossible.
      tol: convergence tolerance on ``max |V_new - V| / max(1, |V|)`` over reachable cells.
        ``None`` picks ``1e-6`` for float32 and ``1e-11`` for float64.
      max_iters: iteration cap; ``None`` picks ``10 * (H + W) + 500``. Hitting it is reported.
    """

    discount: float = 1.0
    horizon: int | None = None
    tol: float | None = None
    max_iters: int | None = None

    def __post_init__(self):
        if not (0.0 < float(self.discount) <= 1.0):
            raise ValueError(f"discount must be in (0, 1], got {self.discount!r}")
        if self.horizon is not None and (int(self.horizon) != self.horizon or self.horizon < 1):
            raise ValueError(f"horizon must be a positive integer or None, got {self.horizon!r}")
        if self.tol is not None and not (float(self.tol) > 0.0):
            raise ValueError(f"tol must be positive, got {self.tol!r}")
        if self.max_iters is not None and (
            int(self.max_iters) != self.max_iters or self.max_iters < 1
        ):
            raise ValueError(f"max_iters must be a positive integer, got {self.max_iters!r}")


class Dynamics(NamedTuple):
    """Array part of a grid MDP, as it crosses ``jit`` (a pytree).

    Attributes:
      features: ``[H, W, D]`` terrain features.
      passable: ``[H, W]`` bool.
      available: ``[A, H, W]`` bool, move ``a`` is available in cell ``s``.
      num_available: ``[H, W]`` number of available moves.
    """

    features: jax.Array
    passable: jax.Array
    available: jax.Array
    num_available: jax.Array


class SolveSpec(NamedTuple):
    """The static (hashable) description of a solve: moves, slip, discount, horizon, tolerance, cap.

    It is a static argument of the jitted kernels, and the sweep store digests its fields.
    """

    offsets: tuple[tuple[int, int], ...]
    slip: float
    discount: float
    horizon: int | None
    tol: float
    max_iters: int


class GridMDP:
    """An ``H x W`` grid world with terrain features (SPEC 1).

    Args:
      features: ``[H, W, D]`` array of terrain features (channels last, as images). Fractional
        and multi-hot values are allowed; an all-zero cell has no known terrain. Must be finite.
      passable: ``[H, W]`` bool mask; ``None`` means every cell is passable.
      connectivity: 8 (default) or 4 neighbouring moves.
      slip: probability that a move slips to a uniformly chosen *other* available move
        (SPEC 1), in ``[0, 1)``; 0 (default) is deterministic.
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
            if pas.dtype != np.bool_:
                if not np.all(np.isin(pas, (0, 1))):
                    raise ValueError("passable must be boolean (or 0/1)")
                pas = pas.astype(bool)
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
        if not (float(resolution) > 0 and math.isfinite(float(resolution))):
            raise ValueError(f"resolution must be a positive number of metres, got {resolution!r}")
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
        self.dynamics = Dynamics(
            features=jnp.asarray(feats, dtype=dtype),
            passable=jnp.asarray(pas),
            available=jnp.asarray(avail),
            num_available=jnp.asarray(avail.sum(0).astype(np.int32)),
        )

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
        tol = options.tol
        if tol is None:
            tol = 1e-6 if self.dtype == jnp.float32 else 1e-11
        max_iters = options.max_iters or (10 * (H + W) + 500)
        return SolveSpec(
            self._offsets,
            self.slip,
            float(options.discount),
            options.horizon,
            float(tol),
            int(max_iters),
        )

    def action_index(self, step) -> int:
        """Index of the move ``(d_row, d_col)``, or ``-1`` if it is not a move of this grid."""
        try:
            return self._offsets.index(tuple(int(v) for v in step))
        except ValueError:
            return -1

    def validate(self, demo: Demonstration, index: int = 0) -> None:
        """Check that ``demo`` is a valid path on this grid (SPEC 1).

        Raises:
          ValueError: naming demonstration ``index`` and the offending step when a cell is off
            the grid, impassable, or a step is not a move under this connectivity.
        """
        cells = demo.cells
        H, W = self.shape
        name = f"demonstration {index}"
        at = [tuple(c) for c in cells.tolist()]  # plain ints for the messages
        off = (cells[:, 0] < 0) | (cells[:, 0] >= H) | (cells[:, 1] < 0) | (cells[:, 1] >= W)
        if off.any():
            t = int(np.argmax(off))
            raise ValueError(f"{name}: cell {t} {at[t]} is off the {H}x{W} map")
        blocked = ~self.passable_np[cells[:, 0], cells[:, 1]]
        if blocked.any():
            t = int(np.argmax(blocked))
            raise ValueError(f"{name}: cell {t} {at[t]} is impassable (an obstacle)")
        steps = np.diff(cells, axis=0)
        for t, st in enumerate(steps):
            if self.action_index(st) < 0:
                raise ValueError(
                    f"{name}: step {t} from {at[t]} to {at[t + 1]} is not a "
                    f"move to a neighbour under {self.connectivity}-connectivity"
                )

    def demo_actions(self, demo: Demonstration) -> np.ndarray:
        """``[T-1]`` action indices of a validated demonstration."""
        return np.array([self.action_index(s) for s in np.diff(demo.cells, axis=0)], np.int32)

    def reward_map(self, weights, *, beta, step_cost) -> jax.Array:
        """``r(s) = beta * w . phi(s) - c`` as an ``[H, W]`` map (SPEC 2, (3.4))."""
        w = jnp.asarray(weights, self.dtype)
        chex.assert_shape(w, (self.num_features,))
        return reward_map(self.dynamics.features, beta * w, step_cost)


def available_moves(passable: np.ndarray, offsets) -> np.ndarray:
    """``[A, H, W]`` bool: move ``a`` from cell ``s`` stays on the grid and enters a passable
    cell, and ``s`` itself is passable (SPEC 1)."""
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
    chex.assert_rank(features, 3)
    chex.assert_shape(theta, (features.shape[-1],))
    # an explicit multiply-add over D (D is small) beats a dot on CPU for [H, W, D] @ [D]
    r = features[..., 0] * theta[0]
    for i in range(1, features.shape[-1]):
        r = r + features[..., i] * theta[i]
    return r - jnp.asarray(step_cost, features.dtype)


# ----------------------------------------------------------------------------------------------
# kernels for one reward map


def _neighbours(x: jax.Array, offsets, fill) -> list[jax.Array]:
    """``[x(s + o) for o in offsets]``, ``fill`` outside the grid. ``x`` is ``[H, W]``."""
    H, W = x.shape
    xp = jnp.pad(x, 1, constant_values=fill)
    return [jax.lax.slice(xp, (1 + dr, 1 + dc), (1 + dr + H, 1 + dc + W)) for dr, dc in offsets]


def _push(x_list: list[jax.Array], offsets) -> jax.Array:
    """``y(s) = sum_a x_a(s - o_a)``: move the mass ``x_a`` one step along move ``a``."""
    H, W = x_list[0].shape
    out = None
    for x, (dr, dc) in zip(x_list, offsets, strict=True):
        xp = jnp.pad(x, 1)
        y = jax.lax.slice(xp, (1 - dr, 1 - dc), (1 - dr + H, 1 - dc + W))
        out = y if out is None else out + y
    return out


def _logsumexp_list(xs: list[jax.Array]) -> jax.Array:
    """Unrolled ``logsumexp`` over a list of equally shaped arrays (finite inputs).

    XLA on CPU runs this about 30x faster than ``logsumexp(stack(xs), axis=0)``.
    """
    m = xs[0]
    for x in xs[1:]:
        m = jnp.maximum(m, x)
    s = jnp.exp(xs[0] - m)
    for x in xs[1:]:
        s = s + jnp.exp(x - m)
    return m + jnp.log(s)


def _action_values(v_next: list[jax.Array], r, dyn: Dynamics, st: SolveSpec) -> list[jax.Array]:
    """``Q(s, a)`` for every move from the neighbour values ``v_next[a] = V(s + o_a)``.

    Deterministic: ``Q_a = r + gamma V(s + o_a)``. With slip ``p`` and ``n`` available moves:
    ``Q_a = r + gamma [(1 - p) V(s + o_a) + p / (n - 1) sum_{b != a} V(s + o_b)]`` (SPEC 1-2).
    Unavailable moves get :data:`NEG`.
    """
    g = st.discount
    if st.slip == 0.0:
        if g == 1.0:
            return [r + vn for vn in v_next]
        return [r + g * vn for vn in v_next]
    avail = dyn.available
    vm = [jnp.where(avail[a], vn, 0.0) for a, vn in enumerate(v_next)]
    total = vm[0]
    for x in vm[1:]:
        total = total + x
    n = dyn.num_available.astype(r.dtype)
    many = n > 1.5
    p_other = jnp.where(many, st.slip / jnp.maximum(n - 1.0, 1.0), 0.0)
    p_self = jnp.where(many, 1.0 - st.slip, 1.0)
    out = []
    for a in range(len(v_next)):
        ev = p_self * vm[a] + p_other * (total - vm[a])
        out.append(jnp.where(avail[a], r + g * ev, NEG))
    return out


def _bellman(v, r, goal_mask, dyn: Dynamics, st: SolveSpec):
    """One synchronous soft Bellman sweep (SPEC 2); ``V(g) = 0``, impassable cells ``NEG``."""
    q = _action_values(_neighbours(v, st.offsets, NEG), r, dyn, st)
    new = _logsumexp_list(q)
    fixed = jnp.where(goal_mask, 0.0, NEG).astype(v.dtype)
    return jnp.where(dyn.passable & ~goal_mask, jnp.maximum(new, NEG), fixed)


class ValueResult(NamedTuple):
    """Soft value iteration output for one goal.

    Attributes:
      values: ``[H, W]`` soft values (``NEG`` where the goal cannot be reached).
      converged: bool scalar.
      num_iters: int scalar, sweeps done.
    """

    values: jax.Array
    converged: jax.Array
    num_iters: jax.Array


def soft_value_iteration(
    reward: jax.Array, goal_mask: jax.Array, dyn: Dynamics, st: SolveSpec
) -> ValueResult:
    """Soft value iteration for one reward map and one goal (SPEC 2).

    Iterates ``V <- r + log sum_a exp(gamma E[V(s')])`` from ``V = NEG`` (``V(g) = 0``) until
    ``max |V_new - V| / max(1, |V|) < tol`` over reachable cells or ``max_iters`` sweeps; with
    a finite ``horizon`` exactly ``horizon`` sweeps (a differentiable ``fori_loop``).

    Args:
      reward: ``[H, W]`` reward ``r(s) = beta w . phi(s) - c``.
      goal_mask: ``[H, W]`` bool, true at the goal cell only.
      dyn: the grid's :class:`Dynamics`.
      st: static solver description (:meth:`GridMDP.static`).

    Returns:
      :class:`ValueResult`.
    """
    chex.assert_rank(reward, 2)
    chex.assert_equal_shape([reward, goal_mask])
    v0 = jnp.where(goal_mask, 0.0, NEG).astype(reward.dtype)

    if st.horizon is not None:
        v = jax.lax.fori_loop(
            0, st.horizon, lambda _, v: _bellman(v, reward, goal_mask, dyn, st), v0
        )
        return ValueResult(v, jnp.array(True), jnp.array(st.horizon, jnp.int32))

    if st.slip == 0.0 and st.discount == 1.0:
        return _soft_vi_scaled(reward, goal_mask, dyn, st)

    def cond(carry):
        _, delta, it = carry
        return (delta >= st.tol) & (it < st.max_iters)

    def body(carry):
        v, _, it = carry
        new = _bellman(v, reward, goal_mask, dyn, st)
        reach = new > _REACH
        rel = jnp.abs(new - v) / jnp.maximum(1.0, jnp.abs(new))
        delta = jnp.max(jnp.where(reach, rel, 0.0))
        return new, delta, it + 1

    init = (v0, jnp.array(jnp.inf, reward.dtype), jnp.array(0, jnp.int32))
    v, delta, it = jax.lax.while_loop(cond, body, init)
    return ValueResult(v, delta < st.tol, it)


SCALED_BLOCK = 16
"""Sweeps between re-centrings of the scaled solver."""

HARD_BLOCK = 4
"""Max-plus sweeps between convergence checks of the scaled solver's start."""

FORWARD_BLOCK = 8
"""Forward-pass steps between checks of the remaining mass."""


def _soft_vi_scaled(reward, goal_mask, dyn: Dynamics, st: SolveSpec) -> ValueResult:
    r"""Soft value iteration for deterministic, undiscounted moves, in a re-centred exp domain.

    The same iterates as the log-domain sweep ``V <- r + logsumexp_a V(s + o_a)``, computed
    without an ``exp`` per cell and move. With ``Z = exp(V - L)`` for a reference ``L`` the
    sweep is linear (a Jacobi step of the soft Bellman system):

    .. math:: Z'(s) = \sum_a K_a(s) Z(s + o_a), \qquad K_a(s) = \exp(r(s) + L(s + o_a) - L(s)).

    1. ``L`` starts as the hard (max-plus) fixed point ``L(s) = r(s) + max_a L(s + o_a)``,
       found with max/add sweeps only (it also decides reachability).
    2. Blocks of :data:`SCALED_BLOCK` linear sweeps follow; after each block ``L <- L + log Z``
       (re-centring) and ``K`` is recomputed: one ``exp`` per cell and move per block.

    Starting from the hard fixed point, the soft iterates increase monotonically and each sweep
    changes ``V`` by at most ``log A``, so ``K <= A`` and ``Z <= A^block``: nothing overflows
    whatever the reward scale (very negative ``K`` exponents only underflow, harmlessly).
    """
    offs = st.offsets
    dtype = reward.dtype
    free = dyn.passable & ~goal_mask
    fixed = jnp.where(goal_mask, 0.0, NEG).astype(dtype)

    def hard_cond(carry):
        _, changed, it = carry
        return changed & (it < st.max_iters)

    def hard_sweep(lv):
        nb = _neighbours(lv, offs, NEG)
        m = nb[0]
        for x in nb[1:]:
            m = jnp.maximum(m, x)
        return jnp.where(free, jnp.maximum(reward + m, NEG), fixed)

    def hard_body(carry):  # HARD_BLOCK sweeps per convergence check
        lv, _, it = carry
        for _ in range(HARD_BLOCK - 1):
            lv = hard_sweep(lv)
        new = hard_sweep(lv)
        return new, jnp.any(new != lv), it + HARD_BLOCK

    lv, changed, it_hard = jax.lax.while_loop(
        hard_cond, hard_body, (fixed, jnp.array(True), jnp.array(0, jnp.int32))
    )
    reach = lv > _REACH
    active = free & reach
    goal_z = goal_mask.astype(dtype)

    def sweep(z, k):
        nz = _neighbours(z, offs, 0.0)
        s = k[0] * nz[0]
        for ka, za in zip(k[1:], nz[1:], strict=True):
            s = s + ka * za
        return jnp.where(active, s, goal_z)

    def cond(carry):
        _, delta, it = carry
        return (delta >= st.tol) & (it < st.max_iters)

    def body(carry):
        lc, _, it = carry
        k = [jnp.exp(jnp.clip(reward + n - lc, -85.0, 85.0)) for n in _neighbours(lc, offs, 0.0)]
        z = jnp.where(reach, 1.0, 0.0).astype(dtype)
        z = jax.lax.fori_loop(0, SCALED_BLOCK - 1, lambda _, z: sweep(z, k), z, unroll=5)
        z_last = sweep(z, k)
        safe = jnp.where(active, 1.0, 0.0)
        v_prev = jnp.log(jnp.where(active, z, 1.0))
        v_new = jnp.log(jnp.where(active, z_last, 1.0))
        new_lc = lc + v_new * safe
        rel = jnp.abs(v_new - v_prev) / jnp.maximum(1.0, jnp.abs(new_lc))
        delta = jnp.max(jnp.where(active, rel, 0.0))
        return new_lc, delta, it + SCALED_BLOCK

    lc0 = jnp.where(reach, lv, 0.0)
    init = (lc0, jnp.array(jnp.inf, dtype), it_hard)
    lc, delta, it = jax.lax.while_loop(cond, body, init)
    v = jnp.where(reach, lc, NEG)
    return ValueResult(v, (delta < st.tol) & ~changed, it)


def log_policy(values: jax.Array, reward: jax.Array, dyn: Dynamics, st: SolveSpec) -> jax.Array:
    """``log pi(a | s) = Q(s, a) - logsumexp_b Q(s, b)`` as ``[A, H, W]`` (SPEC 2).

    Unavailable moves and unreachable cells get :data:`NEG`-like values.
    """
    q = _action_values(_neighbours(values, st.offsets, NEG), reward, dyn, st)
    lse = _logsumexp_list(q)
    return jnp.stack([qa - lse for qa in q])


def _move_probs(logpi: jax.Array, dyn: Dynamics, st: SolveSpec) -> list[jax.Array]:
    """Probability of actually moving along each direction under the policy (with slip)."""
    pi = jnp.exp(logpi)
    if st.slip == 0.0:
        return [pi[a] for a in range(pi.shape[0])]
    n = dyn.num_available.astype(pi.dtype)
    many = n > 1.5
    p_other = jnp.where(many, st.slip / jnp.maximum(n - 1.0, 1.0), 0.0)
    p_self = jnp.where(many, 1.0 - st.slip, 1.0)
    return [
        jnp.where(dyn.available[a], p_self * pi[a] + p_other * (1.0 - pi[a]), 0.0)
        for a in range(pi.shape[0])
    ]


def forward_visitation(
    logpi: jax.Array, init: jax.Array, goal_mask: jax.Array, dyn: Dynamics, st: SolveSpec
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Expected state visitation ``D(s) = sum_t mu_t(s)`` from an initial measure (SPEC 2, (3.8)).

    Pushes ``mu_0 = init`` forward through the policy, ``mu_{t+1}(s') = gamma sum_s mu_t(s)
    P(s' | s)``, absorbing mass at the goal (the goal is never counted), until
    ``sum |mu_t| < tol * sum |mu_0|`` or ``max_iters`` steps. ``init`` may be a signed measure
    (the adjoint pass of :func:`demo_log_likelihood`'s gradient).

    Args:
      logpi: ``[A, H, W]`` log policy.
      init: ``[H, W]`` initial measure.
      goal_mask: ``[H, W]`` bool.
      dyn, st: the grid.

    Returns:
      ``(visitation [H, W], converged, steps)``.
    """
    probs = _move_probs(logpi, dyn, st)
    keep = (~goal_mask).astype(init.dtype)
    mu0 = init * keep
    scale = jnp.sum(jnp.abs(mu0))
    tol = st.tol * 0.1

    def cond(carry):
        mu, _, it = carry
        return (jnp.sum(jnp.abs(mu)) > tol * scale) & (it < st.max_iters * 4)

    # pull form: mu'(s) = sum_a P(a at s - o_a) mu(s - o_a), with the incoming move
    # probabilities shifted once, outside the loop (one pad per step instead of one per move)
    incoming = [_push([p], [o]) * keep for p, o in zip(probs, st.offsets, strict=True)]
    back = tuple((-dr, -dc) for dr, dc in st.offsets)

    def step(mu):
        nb = _neighbours(mu, back, 0.0)
        nxt = incoming[0] * nb[0]
        for p_in, m in zip(incoming[1:], nb[1:], strict=True):
            nxt = nxt + p_in * m
        return st.discount * nxt if st.discount != 1.0 else nxt

    def body(carry):  # FORWARD_BLOCK steps per convergence check
        mu, acc, it = carry
        for _ in range(FORWARD_BLOCK):
            mu = step(mu)
            acc = acc + mu
        return mu, acc, it + FORWARD_BLOCK

    mu, acc, it = jax.lax.while_loop(cond, body, (mu0, mu0, jnp.array(0, jnp.int32)))
    return acc, jnp.sum(jnp.abs(mu)) <= tol * scale, it


# ----------------------------------------------------------------------------------------------
# demonstrations as arrays, and the log-likelihood


class DemoArrays(NamedTuple):
    """Demonstrations padded to a common length (a pytree).

    Attributes:
      cells: ``[M, T, 2]`` int32 cells (padded with the goal).
      actions: ``[M, T-1]`` int32 move indices (padded with 0).
      step_mask: ``[M, T-1]`` bool, true on real steps.
      goal_index: ``[M]`` int32 index into ``goals``.
      goals: ``[G, 2]`` int32 distinct goals.
    """

    cells: jax.Array
    actions: jax.Array
    step_mask: jax.Array
    goal_index: jax.Array
    goals: jax.Array


def as_demo_list(demos) -> list[Demonstration]:
    """Accept one :class:`Demonstration`, a sequence of them, or ``[T, 2]`` cell arrays."""
    if isinstance(demos, Demonstration):
        return [demos]
    if isinstance(demos, np.ndarray) and demos.ndim == 2:
        return [Demonstration(demos)]
    out = [d if isinstance(d, Demonstration) else Demonstration(d) for d in demos]
    if not out:
        raise ValueError("no demonstrations given")
    return out


def demo_arrays(mdp: GridMDP, demos) -> DemoArrays:
    """Validate demonstrations against ``mdp`` and pack them (one goal slot per distinct goal)."""
    demos = as_demo_list(demos)
    for i, d in enumerate(demos):
        mdp.validate(d, i)
    goals: list[tuple[int, int]] = []
    for d in demos:
        if d.goal not in goals:
            goals.append(d.goal)
    T = max(len(d) for d in demos)
    M = len(demos)
    cells = np.zeros((M, T, 2), np.int32)
    actions = np.zeros((M, T - 1), np.int32)
    mask = np.zeros((M, T - 1), bool)
    for i, d in enumerate(demos):
        n = len(d)
        cells[i, :n] = d.cells
        cells[i, n:] = d.cells[-1]
        actions[i, : n - 1] = mdp.demo_actions(d)
        mask[i, : n - 1] = True
    gi = np.array([goals.index(d.goal) for d in demos], np.int32)
    return DemoArrays(
        jnp.asarray(cells),
        jnp.asarray(actions),
        jnp.asarray(mask),
        jnp.asarray(gi),
        jnp.asarray(np.array(goals, np.int32).reshape(-1, 2)),
    )


def goal_masks(goals: jax.Array, shape) -> jax.Array:
    """``[G, H, W]`` one-hot goal masks."""
    H, W = shape
    rows = jnp.arange(H)[None, :, None]
    cols = jnp.arange(W)[None, None, :]
    return (rows == goals[:, 0, None, None]) & (cols == goals[:, 1, None, None])


def _demo_step_terms(values, reward, cells, actions, mask, dyn: Dynamics, st: SolveSpec):
    """Per-demonstration ``sum_t log pi(a_t | s_t)`` from a goal's values (SPEC 2).

    Q is evaluated only at the demonstration's cells (a gather of the ``A`` neighbour values),
    so the cost is ``O(T A)`` on top of value iteration. Returns ``-inf`` when a visited cell
    cannot reach the goal.
    """
    H, W = reward.shape
    vp = jnp.pad(values, 1, constant_values=NEG)
    rows, cols = cells[:-1, 0], cells[:-1, 1]
    vn = [vp[rows + 1 + dr, cols + 1 + dc] for dr, dc in st.offsets]  # A x [T-1]
    sub = Dynamics(
        features=None,
        passable=None,
        available=dyn.available[:, rows, cols],
        num_available=dyn.num_available[rows, cols],
    )
    q = _action_values(vn, reward[rows, cols], sub, st)
    lse = _logsumexp_list(q)
    qa = jnp.take_along_axis(jnp.stack(q), actions[None], axis=0)[0]
    terms = jnp.where(mask, qa - lse, 0.0)
    reach = jnp.all(values[cells[:, 0], cells[:, 1]] > _REACH)
    return jnp.where(reach, jnp.sum(terms), -jnp.inf)


class LikelihoodResult(NamedTuple):
    """Per-demonstration log-likelihood and solver diagnostics for one reward map.

    Attributes:
      log_likelihood: ``[M]`` per demonstration.
      converged: ``[G]`` bool per distinct goal.
      num_iters: ``[G]`` sweeps per goal.
    """

    log_likelihood: jax.Array
    converged: jax.Array
    num_iters: jax.Array


def _solve_all_goals(reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec):
    masks = goal_masks(demos.goals, reward.shape)
    return jax.vmap(lambda m: soft_value_iteration(reward, m, dyn, st))(masks), masks


def _ll_from_values(vals: ValueResult, reward, demos: DemoArrays, dyn, st):
    per_demo = jax.vmap(
        lambda c, a, m, g: _demo_step_terms(vals.values[g], reward, c, a, m, dyn, st)
    )(demos.cells, demos.actions, demos.step_mask, demos.goal_index)
    return LikelihoodResult(per_demo, vals.converged, vals.num_iters)


def demo_log_likelihood_plain(reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec):
    """:class:`LikelihoodResult` for one reward map (no custom gradient: the hot path)."""
    vals, _ = _solve_all_goals(reward, demos, dyn, st)
    return _ll_from_values(vals, reward, demos, dyn, st)


def _adjoint_init(demos: DemoArrays, cot, shape, dyn: Dynamics, st: SolveSpec):
    """Per goal: direct counts ``sum_t e_{s_t}`` and the signed measure
    ``mu = sum_t (gamma T(. | s_t, a_t) - e_{s_t})`` weighted by each demo's cotangent."""
    H, W = shape
    G = demos.goals.shape[0]
    dtype = cot.dtype
    M, T1 = demos.actions.shape
    rows = demos.cells[:, :-1, 0]
    cols = demos.cells[:, :-1, 1]
    w = jnp.where(demos.step_mask, cot[:, None], 0.0).astype(dtype)  # [M, T-1]
    gidx = jnp.broadcast_to(demos.goal_index[:, None], (M, T1))
    counts = jnp.zeros((H, W), dtype).at[rows, cols].add(w)
    mu = jnp.zeros((G, H, W), dtype).at[gidx, rows, cols].add(-w)
    offs = jnp.asarray(st.offsets, jnp.int32)
    if st.slip == 0.0:
        nxt = demos.cells[:, 1:]
        mu = mu.at[gidx, nxt[..., 0], nxt[..., 1]].add(st.discount * w)
    else:
        n = dyn.num_available[rows, cols].astype(dtype)
        many = n > 1.5
        p_other = jnp.where(many, st.slip / jnp.maximum(n - 1.0, 1.0), 0.0)
        p_self = jnp.where(many, 1.0 - st.slip, 1.0)
        for b in range(len(st.offsets)):
            avail = dyn.available[b, rows, cols]
            pb = jnp.where(demos.actions == b, p_self, p_other) * avail
            tr = jnp.clip(rows + offs[b, 0], 0, H - 1)
            tc = jnp.clip(cols + offs[b, 1], 0, W - 1)
            mu = mu.at[gidx, tr, tc].add(st.discount * w * pb)
    return counts, mu


@jax.custom_vjp
def _ll_custom(reward, demos, dyn, st_holder):
    return demo_log_likelihood_plain(reward, demos, dyn, st_holder.st).log_likelihood


def _ll_fwd(reward, demos, dyn, st_holder):
    st = st_holder.st
    vals, masks = _solve_all_goals(reward, demos, dyn, st)
    out = _ll_from_values(vals, reward, demos, dyn, st).log_likelihood
    return out, (reward, vals.values, masks, demos, dyn, st_holder)


def _ll_bwd(res, cot):
    reward, values, masks, demos, dyn, st_holder = res
    st = st_holder.st
    counts, mu = _adjoint_init(demos, cot, reward.shape, dyn, st)

    def one_goal(v, m, init):
        lp = log_policy(v, reward, dyn, st)
        return forward_visitation(lp, init, m, dyn, st)[0]

    visit = jax.vmap(one_goal)(values, masks, mu)
    grad = counts + jnp.sum(visit, axis=0)
    zeros = jax.tree_util.tree_map(
        lambda x: (
            np.zeros(x.shape, jax.dtypes.float0)
            if not jnp.issubdtype(x.dtype, jnp.floating)
            else jnp.zeros_like(x)
        ),
        (demos, dyn),
    )
    return (grad, zeros[0], zeros[1], None)


_ll_custom.defvjp(_ll_fwd, _ll_bwd)


@jax.tree_util.register_static
@dataclasses.dataclass(frozen=True)
class _StaticHolder:
    st: SolveSpec


def demo_log_likelihood(reward, demos: DemoArrays, dyn: Dynamics, st: SolveSpec) -> jax.Array:
    """``[M]`` per-demonstration log-likelihood ``sum_t log pi(a_t | s_t)`` (SPEC 2).

    Differentiable in ``reward``. For the infinite-horizon model the gradient is computed by
    the adjoint of the soft Bellman fixed point, one forward pass per goal:

    .. math::

        \\frac{\\partial \\ell}{\\partial r} = \\sum_t e_{s_t} + \\sum_k (\\gamma P_\\pi^\\top)^k
        \\mu, \\qquad \\mu = \\sum_t (\\gamma T(\\cdot | s_t, a_t) - e_{s_t}),

    which for deterministic undiscounted moves is feature matching, ``counts(xi) - D_{s_1}``
    (SPEC 2, (3.8)). The finite-horizon variant is differentiated through its sweeps.
    """
    if st.horizon is not None:
        return demo_log_likelihood_plain(reward, demos, dyn, st).log_likelihood
    return _ll_custom(reward, demos, dyn, _StaticHolder(st))


# ----------------------------------------------------------------------------------------------
# user-facing functions


def log_likelihood(
    mdp: GridMDP,
    demos,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> jax.Array:
    """Log-likelihood of demonstrations, summed over them (SPEC 2, (3.6)-(3.9)).

    ``log P(D | w) = sum_i sum_t log pi_w(a_t | s_t)``, one soft value iteration per distinct
    goal. Differentiable with respect to ``weights`` (feature matching, see
    :func:`demo_log_likelihood`).

    Args:
      mdp: the grid.
      demos: a :class:`Demonstration` or a sequence of them.
      weights: ``[D]`` or ``[B, D]``.
      beta: demonstrator confidence, ``>= 0``.
      step_cost: the step cost ``c`` (required: see :func:`default_step_cost`).
      options: :class:`SolverOptions`.

    Returns:
      A scalar for ``[D]`` weights, ``[B]`` for ``[B, D]``.
    """
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    arrays = demo_arrays(mdp, demos)
    st = mdp.static(options)
    if isinstance(weights, jax.core.Tracer):
        w = weights
    else:
        w = jnp.asarray(check_weights(mdp, weights), mdp.dtype)
    return _log_likelihood_jit(w, jnp.asarray(beta, mdp.dtype), c, arrays, mdp.dynamics, st)


@functools.partial(jax.jit, static_argnums=(5,))
def _log_likelihood_jit(w, beta, c, arrays, dyn, st):
    def one(wv):
        r = reward_map(dyn.features, beta * wv, c)
        return jnp.sum(demo_log_likelihood(r, arrays, dyn, st))

    if w.ndim == 1:
        return one(w)
    return jax.vmap(one)(w)


def expected_feature_counts(
    mdp: GridMDP,
    demo: Demonstration,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> jax.Array:
    """Expected feature counts ``E[phi] = sum_s D(s) phi(s)`` from the demonstration's start to
    its goal (SPEC 2, (3.8)): the start distribution is pushed forward through the policy, mass
    is absorbed at the goal, and the goal is not counted.

    Args:
      mdp: the grid.
      demo: one :class:`Demonstration` (its first cell is the start, its last the goal).
      weights: ``[D]``.
      beta: demonstrator confidence.
      step_cost: the step cost ``c``.

    Returns:
      ``[D]``.
    """
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    (demo,) = as_demo_list(demo)
    mdp.validate(demo)
    w = check_weights(mdp, weights)
    if w.ndim != 1:
        raise ValueError(f"weights must have shape [D], got {w.shape}")
    st = mdp.static(options)
    return _efc_jit(
        jnp.asarray(w, mdp.dtype),
        jnp.asarray(beta, mdp.dtype),
        c,
        jnp.asarray(demo.cells[0]),
        jnp.asarray(demo.cells[-1]),
        mdp.dynamics,
        st,
    )


def state_visitation(
    mdp: GridMDP,
    demo: Demonstration,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> jax.Array:
    """Expected state visitation ``D(s)`` ``[H, W]`` from the demonstration's start (goal
    excluded), as in :func:`expected_feature_counts`."""
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    (demo,) = as_demo_list(demo)
    mdp.validate(demo)
    w = jnp.asarray(check_weights(mdp, weights), mdp.dtype)
    st = mdp.static(options)
    return _visitation_jit(
        w,
        jnp.asarray(beta, mdp.dtype),
        c,
        jnp.asarray(demo.cells[0]),
        jnp.asarray(demo.cells[-1]),
        mdp.dynamics,
        st,
    )


@functools.partial(jax.jit, static_argnums=(6,))
def _visitation_jit(w, beta, c, start, goal, dyn, st):
    r = reward_map(dyn.features, beta * w, c)
    gm = goal_masks(goal[None], r.shape)[0]
    vals = soft_value_iteration(r, gm, dyn, st)
    lp = log_policy(vals.values, r, dyn, st)
    init = jnp.zeros(r.shape, r.dtype).at[start[0], start[1]].set(1.0)
    return forward_visitation(lp, init, gm, dyn, st)[0]


@functools.partial(jax.jit, static_argnums=(6,))
def _efc_jit(w, beta, c, start, goal, dyn, st):
    d = _visitation_jit(w, beta, c, start, goal, dyn, st)
    return jnp.einsum("hw,hwd->d", d, dyn.features)


def soft_values(
    mdp: GridMDP,
    goal,
    weights,
    *,
    beta: float,
    step_cost: float,
    options: SolverOptions | None = None,
) -> ValueResult:
    """Soft values ``V [H, W]`` towards ``goal`` ``(row, col)``, ``-inf`` where unreachable
    (SPEC 2), with the convergence flag and the number of sweeps."""
    beta = check_beta(beta)
    c = check_step_cost(step_cost)
    H, W = mdp.shape
    g = tuple(int(v) for v in goal)
    if not (0 <= g[0] < H and 0 <= g[1] < W) or not mdp.passable_np[g]:
        raise ValueError(f"goal {g} is off the map or impassable")
    w = jnp.asarray(check_weights(mdp, weights), mdp.dtype)
    st = mdp.static(options)
    res = _values_jit(w, jnp.asarray(beta, mdp.dtype), c, jnp.asarray(g), mdp.dynamics, st)
    return ValueResult(
        jnp.where(res.values > _REACH, res.values, -jnp.inf), res.converged, res.num_iters
    )


@functools.partial(jax.jit, static_argnums=(5,))
def _values_jit(w, beta, c, goal, dyn, st):
    r = reward_map(dyn.features, beta * w, c)
    return soft_value_iteration(r, goal_masks(goal[None], r.shape)[0], dyn, st)
