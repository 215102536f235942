"""``rabrl ask``: yes/no questions to the operator, ranked by exact information gain, and a
costmap refitted with the answers (§11.2).

    rabrl ask SCENARIO [--top 8] [--features mud] [--noise 0.05]
    rabrl ask SCENARIO --answer "grass>gravel:yes" [--answer "mud>=0:no" ...] [--out DIR]

Without ``--answer``: fits the exact posterior of the scenario's demonstrations and prints the
top questions (:func:`rabrl_jax.suggest_questions`): their short form (what ``--answer``
reads), the expected information gain in bits, the probability of "yes", and the question in
words. With answers: conditions the posterior on each (:meth:`rabrl_jax.Posterior.answer`,
error rate ``--noise``), prints each terrain's entropy and risk-averse weight before and
after, writes ``DIR/costmap.{pgm,yaml}``, its risk layers and ``DIR/weights.yaml`` as
``rabrl fit`` does (``DIR`` defaults to ``ask-<scenario name>``), and prints the next
questions. An answer to a threshold question that every value of ``W`` answers alike
(``mud>=5`` with ``W = {-2, -1, 0, 1}``) is refused before any work: it would change nothing.
"""

from __future__ import annotations

import numpy as np

from rabrl_jax.cli.args import allow_number_lists, check_count, check_out_dir
from rabrl_jax.cli.shared import (
    add_costmap_options,
    add_model_options,
    add_progress_option,
    check_costmap_options,
    check_fit_outputs,
    fit_posterior,
    note,
    write_fit_outputs,
)

DEFAULT_NOISE = 0.05


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "ask",
        help="yes/no questions to the operator by information gain; refit with the answers",
        description=(
            "Rank yes/no questions about the terrain weights ('is mud worse than grass?') by "
            "their exact expected information gain; with --answer, condition the posterior on "
            "the answers and write the costmap as 'rabrl fit' does."
        ),
    )
    add_costmap_options(p, add_model_options(p))
    p.add_argument(
        "--answer", action="append", default=[], metavar="QUESTION:yes|no",
        help="an answer, e.g. 'grass>gravel:yes' or 'mud>=0:no' (repeatable; the questions' "
        "short forms as printed; OP one of >=, >, <=, <; a number is a reward-scale threshold)",
    )  # fmt: skip
    p.add_argument(
        "--noise", type=float, default=DEFAULT_NOISE,
        help=f"probability that an answer is wrong, in (0, 0.5) ({DEFAULT_NOISE:g})",
    )  # fmt: skip
    p.add_argument("--top", type=int, default=8, help="questions printed (8)")
    p.add_argument(
        "--features", default=None,
        help="comma list of terrains the gain is about (default: all, the whole weight vector)",
    )  # fmt: skip
    p.add_argument("--out", default=None, help="output folder with --answer (ask-<scenario>)")
    add_progress_option(p)
    allow_number_lists(p)
    p.set_defaults(run=run)


def _check(args):
    """Every option that needs no scenario, before any work; returns the model."""
    from rabrl_jax.engine.questions import check_noise

    model = check_costmap_options(args)
    check_count(args.top, "--top", 1)
    try:
        check_noise(args.noise)
    except ValueError:
        raise ValueError(f"--noise must be in (0, 0.5), got {args.noise}") from None
    if args.out is not None and not args.answer:  # nothing is written without answers
        raise ValueError("--out only applies with --answer: without answers nothing is written")
    if args.out is not None:
        check_out_dir(args.out)
    return model


def _parse(args, names, values):
    """``(answers, features)`` read against the scenario's terrain names; an answer to a
    threshold question that the value set ``values`` decides is refused (module doc)."""
    from rabrl_jax.engine.questions import parse_answer

    answers = []
    for text in args.answer:
        try:
            answers.append(parse_answer(text, names))
        except ValueError as e:
            raise ValueError(f"--answer: {e}") from None
        _refuse_decided(answers[-1][0], text, names, values)
    feats = None
    if args.features is not None:
        feats = [f.strip() for f in args.features.split(",") if f.strip()]
        bad = [f for f in feats if f not in names]
        if bad or not feats:
            raise ValueError(
                f"--features: unknown terrain(s) {bad or [args.features]}; the terrains are "
                f"{list(names)}"
            )
    return answers, feats


def _refuse_decided(q, text: str, names, values) -> None:
    """A threshold outside the values' range (``mud>=5`` with ``W = {-2, -1, 0, 1}``) gets the
    same answer from every weight vector: answered, it changes nothing (as a noisy mistake, or
    as what the values already say), which reads as if the operator's answer had been used."""
    if q.threshold is None:
        return
    w = np.zeros((len(values), len(names)))
    w[:, q.feature] = values
    holds = q.holds(w)
    if holds.all() or not holds.any():
        every = "yes" if holds.all() else "no"
        vals = ", ".join(f"{v:g}" for v in values)
        raise ValueError(
            f"--answer {text!r}: every value of W = {{{vals}}} answers {every} to "
            f"'{q.short}', so the answer would change nothing; give a threshold inside the "
            "values' range (--values sets W)"
        )


def _print_questions(scen_name, qs, top: int, noise: float, feats) -> None:
    about = "the whole weight vector" if feats is None else ", ".join(feats)
    print(
        f"rabrl ask {scen_name}: {len(qs)} questions; gain = expected information about "
        f"{about} (bits), answers wrong with probability {noise:g}"
    )
    width = max(8, *(len(q.short) for q in qs[:top]))
    print(f"{'rank':>4}  {'answer as':<{width}}  {'gain':>6}  {'P(yes)':>6}  question")
    for i, q in enumerate(qs[:top], start=1):
        print(f"{i:>4}  {q.short:<{width}}  {q.gain:6.3f}  {q.p_yes:6.3f}  {q.text}")


def _write(out, scen, args, post, weights, ent, values, c, answers) -> None:
    meta = {
        "method": "discrete",
        "prior": args.prior,
        "answers": [f"{q.short}:{'yes' if yes else 'no'}" for q, yes in answers],
        "answer_noise": float(args.noise),
        "dtype": "float32",
    }
    write_fit_outputs(out, scen, post, weights, ent, values, args=args, step_cost=c, meta=meta)


def run(args) -> int:
    import rabrl_jax as rj
    from rabrl_jax.scenarios import load_scenario

    model = _check(args)
    scen = load_scenario(args.scenario)
    names = tuple(scen.terrains)
    answers, feats = _parse(args, names, model.values)
    out = check_out_dir(args.out or f"ask-{scen.name}") if answers else None
    if out is not None:
        check_fit_outputs(out, scen)
    space = rj.RewardSpace(model.values, scen.mdp.num_features)
    c = (
        rj.default_step_cost(scen.mdp, space, args.beta)
        if args.step_cost is None
        else args.step_cost
    )
    post = fit_posterior(scen, model, args=args, step_cost=c)
    if answers:
        h0 = post.entropy()
        w0 = np.asarray(rj.risk_averse_weights(post, args.epsilon), np.float64)
        for q, yes in answers:
            note(args, f"answer {q.short}: {'yes' if yes else 'no'} ({q.text})")
            post = post.answer(q, yes, noise=args.noise)
        h1 = post.entropy()
        w1 = np.asarray(rj.risk_averse_weights(post, args.epsilon), np.float64)
        print(
            f"rabrl ask {scen.name}: {len(answers)} answer(s), noise {args.noise:g}: "
            + "; ".join(f"{q.short}:{'yes' if y else 'no'}" for q, y in answers)
        )
        heads = ("entropy before", "after", "weight before", "after")
        print(f"{'terrain':<12} " + " ".join(f"{h:>{max(7, len(h))}}" for h in heads))
        for i, n in enumerate(names):
            print(f"{n:<12} {h0[i]:14.3f} {h1[i]:7.3f} {w0[i]:14.3f} {w1[i]:7.3f}")
        _write(out, scen, args, post, w1, h1, model.values, c, answers)
    qs = rj.suggest_questions(post, features=feats, noise=args.noise, names=names)
    _print_questions(scen.name, qs, args.top, args.noise, feats)
    return 0
