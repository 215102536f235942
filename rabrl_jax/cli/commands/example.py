"""``rabrl example``: the built-in small example of the engine core (§2-5).

Generates a map with three terrains where the demonstrations avoid the third one entirely,
learns the exact posterior, and prints marginals, normalised entropies and risk-averse weights.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_count
from rabrl_jax.cli.shared import (
    add_model_options,
    add_progress_option,
    check_epsilon,
    model_from_args,
    note,
)


def make_example(seed: int = 0, size: int = 32):
    """A ``size x size`` map: asphalt road bands over grass, with a mud patch the
    demonstrations never touch, some obstacles; 3 demonstrations along the roads."""
    import rabrl_jax as rj

    rng = np.random.default_rng(seed)
    lab = np.zeros((size, size), int)  # 0 grass
    lab[size // 4 : size // 4 + 3, :] = 1  # asphalt rows
    lab[:, size // 2 : size // 2 + 3] = 1  # asphalt column
    lab[-size // 4 :, : size // 4] = 2  # mud, far from the demonstrations
    lab = np.where(rng.random(lab.shape) < 0.03, rng.integers(0, 2, lab.shape), lab)
    lab[-size // 4 :, : size // 4] = 2
    pas = rng.random((size, size)) > 0.05
    r0 = size // 4 + 1
    c0 = size // 2 + 1
    demos = [
        [(r0, c) for c in range(1, size - 1)],
        [(r, c0) for r in range(1, size - 1)],
        [(r0, c) for c in range(2, c0 + 1)] + [(r, c0) for r in range(r0 + 1, size - 2)],
    ]
    for d in demos:
        for cell in d:
            pas[cell] = True
    phi = np.eye(3)[lab]
    return rj.GridMDP(phi, pas), [rj.Demonstration(d) for d in demos], ("grass", "asphalt", "mud")


def add_parser(sub) -> None:
    p = sub.add_parser(
        "example",
        help="learn a posterior on a small generated map",
        description=(
            "Generate a map of grass, asphalt roads and a mud patch that the three "
            "demonstrations never touch, compute the exact posterior over W^3, and print each "
            "terrain's marginals, normalised entropy, mean and risk-averse weight."
        ),
    )
    g = add_model_options(p, scenario=False)
    g.add_argument(
        "--epsilon",
        type=float,
        default=0.01,
        help="acceptable risk of the entropy rule, in [0, 1] (0.01)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the generated map (0)")
    p.add_argument("--size", type=int, default=32, help="map side in cells, >= 12 (32)")
    add_progress_option(p)
    allow_number_lists(p)
    p.set_defaults(run=run)


def run(args) -> int:
    import rabrl_jax as rj

    model = model_from_args(args)
    check_epsilon(args.epsilon)
    check_count(args.seed, "--seed", 0)
    if args.size < 12:
        raise ValueError(f"--size must be at least 12, got {args.size}")
    mdp, demos, names = make_example(args.seed, args.size)
    check_example_memory(mdp, demos, args.size)
    space = rj.RewardSpace(model.values, mdp.num_features)
    note(args, f"the exact posterior over {space.size} weight vectors (compiling first) ...")
    t0 = time.perf_counter()
    post = rj.discrete_posterior(mdp, demos, space, beta=model.beta, prior=model.log_prior())
    dt = time.perf_counter() - t0
    sel = post.risk_averse_weights(args.epsilon)
    print(
        f"map {mdp.shape[0]}x{mdp.shape[1]}, {len(demos)} demonstrations, |W|^D = {space.size}, "
        f"beta = {args.beta}, step cost = {post.step_cost:.3f}, {dt:.2f} s"
    )
    head = " ".join(f"P(w={v:g})" for v in space.values)
    print(f"{'feature':<10} {head}  entropy  E[w]    risk-averse (eps={args.epsilon:g})")
    for i, name in enumerate(names):
        probs = " ".join(
            f"{p:>{len(f'P(w={v:g})')}.3f}"
            for p, v in zip(post.marginals()[i], space.values, strict=True)
        )
        print(f"{name:<10} {probs}  {post.entropy()[i]:7.3f}  {post.mean()[i]:6.3f}  {sel[i]:6.3f}")
    return 0


def check_example_memory(mdp, demos, size: int) -> None:
    """Refuse, in this command's own terms, a ``--size`` whose one weight vector needs more
    memory than the exact posterior's default budget per device (the library's message names
    ``memory_budget``, which this command has no option for).

    Raises:
      ValueError: naming the memory one vector needs and the largest ``--size`` that fits.
    """
    from rabrl_jax.engine import budget

    need = budget.bytes_per_vector(mdp, len({d.goal for d in demos}))
    cap = budget.DEFAULT_MEMORY_BUDGET
    if need > cap:
        side = int((size + 2) * math.sqrt(cap / need)) - 2
        raise ValueError(
            f"--size {size}: one weight vector needs about {need / 2**20:.0f} MiB, more than "
            f"the {cap / 2**20:.0f} MiB per device the exact posterior may use; use --size "
            f"{side} or less"
        )
