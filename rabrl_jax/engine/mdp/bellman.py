"""The soft Bellman operator's array kernels, shared by the solvers and the forward pass:
neighbour shifts, the unrolled ``logsumexp``, action values and one soft Bellman sweep (§1-2)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rabrl_jax.engine.mdp.spec import NEG, Dynamics, SolveSpec


def neighbours(x: jax.Array, offsets, fill) -> list[jax.Array]:
    """``[x(s + o) for o in offsets]``, ``fill`` outside the grid. ``x`` is ``[H, W]``."""
    H, W = x.shape
    xp = jnp.pad(x, 1, constant_values=fill)
    return [jax.lax.slice(xp, (1 + dr, 1 + dc), (1 + dr + H, 1 + dc + W)) for dr, dc in offsets]


def push(x_list: list[jax.Array], offsets) -> jax.Array:
    """``y(s) = sum_a x_a(s - o_a)``: move the mass ``x_a`` one step along move ``a``."""
    H, W = x_list[0].shape
    out = None
    for x, (dr, dc) in zip(x_list, offsets, strict=True):
        xp = jnp.pad(x, 1)
        y = jax.lax.slice(xp, (1 - dr, 1 - dc), (1 - dr + H, 1 - dc + W))
        out = y if out is None else out + y
    return out


def logsumexp_list(xs: list[jax.Array]) -> jax.Array:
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


def action_values(v_next: list[jax.Array], r, dyn: Dynamics, st: SolveSpec) -> list[jax.Array]:
    """``Q(s, a)`` for every move from the neighbour values ``v_next[a] = V(s + o_a)``.

    Deterministic: ``Q_a = r + gamma V(s + o_a)``. With slip ``p`` and ``n`` available moves:
    ``Q_a = r + gamma [(1 - p) V(s + o_a) + p / (n - 1) sum_{b != a} V(s + o_b)]`` (§1-2).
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


def bellman(v, r, goal_mask, dyn: Dynamics, st: SolveSpec):
    """One synchronous soft Bellman sweep (§2); ``V(g) = 0``, impassable cells ``NEG``."""
    q = action_values(neighbours(v, st.offsets, NEG), r, dyn, st)
    new = logsumexp_list(q)
    fixed = jnp.where(goal_mask, 0.0, NEG).astype(v.dtype)
    return jnp.where(dyn.passable & ~goal_mask, jnp.maximum(new, NEG), fixed)
