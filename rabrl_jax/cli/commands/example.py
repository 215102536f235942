"""``rabrl example``: the built-in small example of the engine core (§2-5).

Generates a map with three terrains where the demonstrations avoid the third one entirely,
learns the exact posterior, and prints marginals, normalised entropies and risk-averse weights.
"""

from __future__ import annotations

import math
import time

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_count, parse_numbers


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
    p.add_argument(
        "--beta", type=float, default=0.3, help="demonstrator confidence beta >= 0 (0.3)"
    )
    p.add_argument(
        "--epsilon", type=float, default=0.01, help="acceptable risk epsilon in [0, 1] (0.01)"
    )
    p.add_argument(
        "--values", default="-2,-1,0,1", help="the value set W, a comma list (-2,-1,0,1)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the generated map (0)")
    p.add_argument("--size", type=int, default=32, help="map side in cells, >= 12 (32)")
    allow_number_lists(p)
    p.set_defaults(run=run)


def run(args) -> int:
    import rabrl_jax as rj

    if not (math.isfinite(args.beta) and args.beta >= 0):
        raise ValueError(f"--beta must be >= 0, got {args.beta}")
    if not (0.0 <= args.epsilon <= 1.0):
        raise ValueError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    check_count(args.seed, "--seed", 0)
    if args.size < 12:
        raise ValueError(f"--size must be at least 12, got {args.size}")
    mdp, demos, names = make_example(args.seed, args.size)
    values = parse_numbers(args.values, "--values", min_count=2, ranges=False)
    space = rj.RewardSpace(values, mdp.num_features)
    t0 = time.perf_counter()
    post = rj.discrete_posterior(
        mdp, demos, space, beta=args.beta, prior=rj.priors.modified_uniform()
    )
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
