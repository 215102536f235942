"""Closing the loop with the operator (§11.2) on the built-in village of §8: what a round of
active learning costs with :meth:`Posterior.update` against a refit, and what the operator's
time buys as demonstrations or as yes/no questions.

(a) Active demonstrations. From the exact posterior of the village's training demonstrations
    (modified uniform prior, ``beta = 0.3``, ``W = {-2, -1, 0, 1}``, as in :mod:`.village`),
    ``k`` rounds of: rank candidate queries by the expected drop of mud's entropy
    (:func:`rabrl_jax.suggest_demonstrations`), let the hidden demonstrator of
    :mod:`.cvar_and_queries` (grass -2, asphalt 1, mud -2, Boltzmann-rational, seeded) drive
    the top query, and add the drive with :meth:`Posterior.update`. Each round also refits
    the posterior on all demonstrations (:func:`rabrl_jax.discrete_posterior`) for the time
    and the check that both agree.

(b) Questions. From the same posterior, ``k`` rounds of: the top question about mud
    (:func:`rabrl_jax.suggest_questions`, ``features=["mud"]``), answered by the hidden
    demonstrator's weights with error rate ``noise`` (a seeded coin flips the true answer),
    conditioned with :meth:`Posterior.answer`.

The operator's time is an estimate, stated in the report: :data:`QUESTION_MINUTES` per
question (read it, answer yes or no), and per demonstration :data:`DRIVE_SETUP_MINUTES` to
bring the robot to the start and start the log plus the drive at :data:`DRIVE_SPEED_M_PER_MIN`.

Writes into the output folder: ``results.md``, ``rounds.csv`` (one row per strategy and
round), ``operator_loop.png``.

Run: ``python -m rabrl_jax.experiments.operator_loop --out results/operator_loop [--small]``.
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from pathlib import Path

import numpy as np

QUESTION_MINUTES = 0.25
"""Operator minutes per yes/no question (15 s: read it, answer)."""
DRIVE_SETUP_MINUTES = 1.0
"""Operator minutes per demonstration before the drive (to the start, start the log)."""
DRIVE_SPEED_M_PER_MIN = 60.0
"""Teleoperated drive speed (1 m/s)."""
NOISE = 0.05
"""The answers' error rate, in the model and in the simulated operator."""
H_TARGET = 0.1
"""The report gives the operator minutes until mud's normalised entropy is at most this."""
NUM_ROUNDS = 5
NUM_DRAWS = 16
CANDIDATE_POINTS = 3


def _drive_minutes(demo, resolution: float) -> float:
    from rabrl_jax.nav.metrics import path_length

    return DRIVE_SETUP_MINUTES + path_length(demo.cells, resolution) / DRIVE_SPEED_M_PER_MIN


def _fit(mdp, demos, space, c, *, keep_values=False):
    import rabrl_jax as rj
    from rabrl_jax.experiments import village as vexp

    return rj.discrete_posterior(
        mdp, list(demos), space, beta=vexp.BETA, prior=rj.priors.modified_uniform(),
        step_cost=c, keep_values=keep_values,
    )  # fmt: skip


def _max_diff(a, b) -> float:
    f = np.isfinite(a) & np.isfinite(b)
    if not np.array_equal(np.isfinite(a), np.isfinite(b)):
        return float("inf")
    return float(np.max(np.abs(a[f] - b[f]))) if f.any() else 0.0


def _state(post, mud: int) -> dict:
    import rabrl_jax as rj
    from rabrl_jax.experiments import village as vexp

    return {
        "H_mud": float(post.entropy()[mud]),
        "w_mud": float(rj.risk_averse_weights(post, vexp.EPSILON)[mud]),
    }


def _twice(fn):
    """``(result, seconds of the first call, seconds of a second call)``: the first call
    includes the compilation of any new shape, the second is the compiled cost."""
    t0 = time.perf_counter()
    out = fn()
    t1 = time.perf_counter()
    fn()
    return out, t1 - t0, time.perf_counter() - t1


def demonstration_rounds(vil, post0, c, *, rounds, draws, points, seed=0, progress=False):
    """Part (a): one record per round (round 0: the training posterior), with the times of
    the ranking, the update and the refit, and the largest ``|log_prob|`` difference between
    update and refit."""
    import jax
    from tqdm.auto import tqdm

    import rabrl_jax as rj
    from rabrl_jax.engine.query_ranking import candidate_grid, suggest_demonstrations
    from rabrl_jax.experiments import cvar_and_queries as cq
    from rabrl_jax.experiments import village as vexp

    scen = vil.scenario
    mdp, mud = scen.mdp, scen.dangerous_index
    cands = candidate_grid(mdp, points=points)
    key = jax.random.key(2000 + seed)
    w_true = np.asarray(cq.HIDDEN_WEIGHTS, np.float64)
    demos, post, minutes = list(scen.demos), post0, 0.0
    recs = [{"strategy": "demonstrations", "round": 0, "minutes": 0.0, **_state(post, mud)}]
    for rnd in tqdm(range(1, rounds + 1), desc="demonstration rounds", disable=not progress):
        k = jax.random.fold_in(key, rnd)
        t0 = time.perf_counter()
        top = suggest_demonstrations(mdp, post, cands, num_samples=draws, features=[mud],
                                     key=jax.random.fold_in(k, 1))[0]  # fmt: skip
        t_rank = time.perf_counter() - t0
        demo = rj.simulate_demonstration(mdp, w_true, top.start, top.goal, beta=vexp.BETA,
                                         step_cost=c, key=jax.random.fold_in(k, 2))  # fmt: skip
        known = top.goal in post.solves.kept_goals
        prev = post
        post, t_update, t_update2 = _twice(lambda p=prev, d=demo: p.update(mdp, d))
        demos.append(demo)
        full, t_refit, t_refit2 = _twice(lambda d=tuple(demos): _fit(mdp, d, post0.space, c))
        minutes += _drive_minutes(demo, mdp.resolution)
        recs.append({
            "strategy": "demonstrations", "round": rnd, "minutes": minutes, **_state(post, mud),
            "step": f"drive {top.start}->{top.goal} ({len(demo) - 1} moves)",
            "goal_known": bool(known), "rank_s": t_rank, "update_first_s": t_update,
            "update_s": t_update2, "refit_first_s": t_refit, "refit_s": t_refit2,
            "max_dlogp": _max_diff(post.log_prob, full.log_prob),
        })  # fmt: skip
    return recs


def question_rounds(vil, post0, *, rounds, noise=NOISE, seed=0):
    """Part (b): one record per round (round 0: the training posterior)."""
    import rabrl_jax as rj
    from rabrl_jax.experiments import cvar_and_queries as cq

    scen = vil.scenario
    mud, names = scen.dangerous_index, tuple(scen.terrains)
    w_true = np.asarray(cq.HIDDEN_WEIGHTS, np.float64)[None]
    rng = np.random.default_rng(3000 + seed)
    post = post0
    recs = [{"strategy": "questions", "round": 0, "minutes": 0.0, **_state(post, mud)}]
    for rnd in range(1, rounds + 1):
        t0 = time.perf_counter()
        q = rj.suggest_questions(post, features=[names[mud]], noise=noise, names=names)[0]
        truth = bool(q.holds(w_true)[0])
        yes = truth if rng.random() >= noise else not truth
        post = post.answer(q, yes, noise=noise)
        recs.append({
            "strategy": "questions", "round": rnd, "minutes": rnd * QUESTION_MINUTES,
            **_state(post, mud), "step": f"{q.short}:{'yes' if yes else 'no'}",
            "gain_bits": q.gain, "rank_s": time.perf_counter() - t0,
        })  # fmt: skip
    return recs


def _table(header, rows) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return "\n".join(lines)


def _write_csv(path: Path, records) -> None:
    keys = []
    for r in records:
        keys += [k for k in r if k not in keys]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        w.writerows(records)


def figure(path: Path, demo_recs, q_recs) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12.5, 3.6))
    r = [x for x in demo_recs if x["round"] > 0]
    x = np.array([x["round"] for x in r])
    axes[0].bar(x - 0.2, [v["update_first_s"] for v in r], 0.4, color="C0", alpha=0.3,
                label="update, first call (compiles)")  # fmt: skip
    axes[0].bar(x - 0.2, [v["update_s"] for v in r], 0.4, color="C0", label="update, compiled")
    axes[0].bar(x + 0.2, [v["refit_first_s"] for v in r], 0.4, color="C3", alpha=0.3,
                label="refit, first call")  # fmt: skip
    axes[0].bar(x + 0.2, [v["refit_s"] for v in r], 0.4, color="C3", label="refit, compiled")
    for xi, v in zip(x, r, strict=True):
        axes[0].annotate("known goal" if v["goal_known"] else "new goal", (xi - 0.2, v["update_s"]),
                         rotation=90, fontsize=6, ha="center", va="bottom")  # fmt: skip
    axes[0].set_yscale("log")
    top = max(max(v["refit_first_s"], v["update_first_s"]) for v in r)
    axes[0].set_ylim(top=top * 60)
    axes[0].set_xticks(x)
    axes[0].set_xlabel("active-learning round")
    axes[0].set_ylabel("seconds")
    axes[0].set_title("adding the round's demonstration", fontsize=9)
    axes[0].legend(fontsize=6, ncol=2, loc="upper center")
    for recs, colour, label in ((demo_recs, "C0", "demonstrations (active)"),
                                (q_recs, "C1", "questions (top about mud)")):  # fmt: skip
        axes[1].plot([v["round"] for v in recs], [v["H_mud"] for v in recs], "o-", color=colour,
                     label=label)  # fmt: skip
        axes[2].plot([v["minutes"] for v in recs], [v["H_mud"] for v in recs], "o-",
                     color=colour, label=label)  # fmt: skip
    axes[1].set_xlabel("round (demonstrations or answers added)")
    axes[1].set_xticks(range(max(len(demo_recs), len(q_recs))))
    axes[2].set_xlabel("operator minutes (estimate, see report)")
    for ax in axes[1:]:
        ax.set_ylabel("normalised entropy of w_mud")
        ax.set_ylim(-0.02, 1.02)
        ax.legend(fontsize=7)
    axes[1].set_title("mud's entropy per round", fontsize=9)
    axes[2].set_title("mud's entropy per operator minute", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _markdown(small, seconds, t_fit, demo_recs, q_recs, noise, draws) -> str:
    r = [x for x in demo_recs if x["round"] > 0]
    rows = [[v["round"], v["step"], "known" if v["goal_known"] else "new",
             f"{v['rank_s']:.1f}", f"{v['update_first_s']:.2f} / {v['update_s']:.3f}",
             f"{v['refit_first_s']:.2f} / {v['refit_s']:.2f}",
             f"{v['refit_s'] / v['update_s']:.0f}x", f"{v['max_dlogp']:.1e}"]
            for v in r]  # fmt: skip
    both = []
    for k in range(max(len(demo_recs), len(q_recs))):
        d = demo_recs[k] if k < len(demo_recs) else None
        q = q_recs[k] if k < len(q_recs) else None
        both.append([k] + [x for v in (d, q) for x in (
            ("", "", "", "") if v is None else
            (v.get("step", "(training)"), f"{v['minutes']:.2f}", f"{v['H_mud']:.3f}",
             f"{v['w_mud']:.3f}"))])  # fmt: skip
    h0 = demo_recs[0]["H_mud"]
    per_min = []
    for name, recs in (("demonstrations", demo_recs), ("questions", q_recs)):
        first, last = recs[1], recs[-1]
        below = next((v for v in recs if v["H_mud"] <= H_TARGET), None)
        drop = h0 - first["H_mud"]
        per_min.append(
            f"{name}: the first round lowers mud's entropy by {drop:.3f} in "
            f"{first['minutes']:.2f} operator minutes ({drop / first['minutes']:.2f} per "
            f"minute); H(mud) <= {H_TARGET:g} "
            + (f"after {below['minutes']:.2f} minutes (round {below['round']})" if below
               else f"not reached in {len(recs) - 1} rounds")
            + f"; {last['H_mud']:.3f} after {last['minutes']:.2f} minutes"
        )  # fmt: skip
    return "\n".join([
        f"# The operator loop ({'small' if small else 'full'} village)",
        "",
        f"Training posterior fitted in {t_fit:.1f} s (kept soft values for updates). Hidden "
        f"demonstrator (grass, asphalt, mud) = (-2, 1, -2); answers wrong with probability "
        f"{noise:g} (model and simulated operator); {draws} Monte Carlo draws per candidate "
        f"query. Runtime {seconds:.0f} s.",
        "",
        "## (a) Active demonstrations: one round's cost, update vs refit",
        "",
        "Each round: rank the candidates (`suggest_demonstrations`), drive the top one, add it "
        "with `Posterior.update` (a goal solved before costs no solve), and, for comparison, "
        "refit on all demonstrations. Times: the first call (with the compilation of any new "
        "shape) / a second call (compiled); the ratio is of the compiled times. `max abs dlog "
        "p`: update vs refit (float32).",
        "",
        _table(["round", "demonstration", "goal", "ranking s", "update s", "refit s",
                "refit / update (compiled)", "max abs dlog p"], rows),  # fmt: skip
        "",
        "## (b) Questions vs demonstrations: mud's entropy and the operator's time",
        "",
        f"Operator time, estimated: {QUESTION_MINUTES:g} min per question (read, answer); per "
        f"demonstration {DRIVE_SETUP_MINUTES:g} min to reach the start and start the log plus "
        f"the drive at {DRIVE_SPEED_M_PER_MIN / 60:g} m/s. H: normalised entropy of w_mud "
        "(3.14); w: mud's risk-averse weight (§5, epsilon 0.01).",
        "",
        _table(["round", "demonstration", "min", "H(mud)", "w_mud", "question:answer", "min",
                "H(mud)", "w_mud"], both),  # fmt: skip
        "",
        "- " + "\n- ".join(per_min),
        "",
    ])  # fmt: skip


def run(
    out_dir,
    *,
    small: bool = False,
    progress: bool = False,
    seed: int = 0,
    rounds: int | None = None,
    num_draws: int | None = None,
    points: int = CANDIDATE_POINTS,
    noise: float = NOISE,
) -> dict:
    """Run both parts on the village and write the report, CSV and figure into ``out_dir``.

    Args:
      small: the reduced village, 2 rounds, 8 draws.
      rounds: rounds of each strategy (default 5, small 2).
      num_draws: Monte Carlo draws per candidate query (default 16, small 8).

    Returns:
      A dict with ``markdown``, ``demonstrations`` and ``questions`` (the records),
      ``seconds`` and ``out_dir``.
    """
    import rabrl_jax as rj
    from rabrl_jax.engine.questions import check_noise
    from rabrl_jax.experiments import village as vexp
    from rabrl_jax.scenarios import village

    t0 = time.perf_counter()
    noise = check_noise(noise)
    k = (2 if small else NUM_ROUNDS) if rounds is None else int(rounds)
    draws = (8 if small else NUM_DRAWS) if num_draws is None else int(num_draws)
    if k < 1 or draws < 2:
        raise ValueError("rounds must be >= 1 and num_draws >= 2")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    vil = village.generate(seed, small=small)
    mdp = vil.scenario.mdp
    space = rj.RewardSpace(vexp.VALUES, mdp.num_features)
    c = rj.default_step_cost(mdp, space, vexp.BETA)
    t1 = time.perf_counter()
    post0 = _fit(mdp, vil.scenario.demos, space, c, keep_values=True)
    t_fit = time.perf_counter() - t1
    d_recs = demonstration_rounds(vil, post0, c, rounds=k, draws=draws, points=points,
                                  seed=seed, progress=progress)  # fmt: skip
    q_recs = question_rounds(vil, post0, rounds=k, noise=noise, seed=seed)
    _write_csv(out / "rounds.csv", d_recs + q_recs)
    figure(out / "operator_loop.png", d_recs, q_recs)
    seconds = time.perf_counter() - t0
    md = _markdown(small, seconds, t_fit, d_recs, q_recs, noise, draws)
    (out / "results.md").write_text(md)
    return {"markdown": md, "demonstrations": d_recs, "questions": q_recs,
            "seconds": seconds, "out_dir": out}  # fmt: skip


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Update vs refit; questions vs demonstrations.")
    p.add_argument("--out", default="results/operator_loop", help="output folder (%(default)s)")
    p.add_argument("--small", action="store_true", help="the reduced village, 2 rounds, 8 draws")
    p.add_argument(
        "--rounds", type=int, default=None, help=f"rounds of each strategy ({NUM_ROUNDS})"
    )
    a = p.parse_args(argv)
    res = run(a.out, small=a.small, rounds=a.rounds, progress=True)
    print(res["markdown"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
