"""What the ``rabrl`` commands share: the scenario and model options, the exact posterior of a
scenario, cells and metres, path files and progress notes.

Commands import this module and :mod:`rabrl_jax.cli.args`, never each other.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np

from rabrl_jax.cli.args import parse_numbers

__all__ = [
    "DEFAULT_BETA",
    "DEFAULT_VALUES",
    "PRIORS",
    "Model",
    "add_model_options",
    "add_progress_option",
    "cell_centres",
    "check_alpha",
    "check_epsilon",
    "fit_posterior",
    "model_from_args",
    "note",
    "parse_cell",
    "write_costmap_files",
    "write_fit_outputs",
    "write_path_csv",
]

PRIORS = ("modified-uniform", "uniform")
"""The priors over the weight vectors a command can use (§3)."""
DEFAULT_BETA = 0.3
DEFAULT_VALUES = "-2,-1,0,1"
SCENARIO_HELP = (
    "scenario .yaml, folder, or built-in name (village, village-small); "
    "'rabrl show SCENARIO' lists its terrains and test cells"
)

PROGRESS_SECONDS = 10.0
"""Show a progress bar (and the estimate) for exact posteriors estimated to take longer."""


def add_model_options(
    parser, *, scenario: bool = True, beta: bool = True, defaults: bool = True, only: str = ""
):
    """The argument group "scenario and model": the scenario, ``--beta``, ``--values`` and
    ``--prior``, with the same names, meanings and defaults in every command.

    Args:
      parser: a command's parser.
      scenario: add the ``scenario`` positional.
      beta: add ``--beta`` (``rabrl sweep`` takes ``--betas`` instead).
      defaults: ``False`` leaves the defaults ``None`` (a command that refuses these options
        in some modes fills them itself, :data:`DEFAULT_BETA`, ...).
      only: text appended to each option's help, e.g. ``" (--risk cvar only)"``.

    Returns:
      The argument group, for a command's own model options.
    """
    g = parser.add_argument_group("scenario and model")
    if scenario:
        g.add_argument("scenario", help=SCENARIO_HELP)
    if beta:
        g.add_argument(
            "--beta",
            type=float,
            default=DEFAULT_BETA if defaults else None,
            help=f"demonstrator confidence beta >= 0 ({DEFAULT_BETA}){only}",
        )
    g.add_argument(
        "--values",
        default=DEFAULT_VALUES if defaults else None,
        help=f"the value set W, a comma list of distinct numbers ({DEFAULT_VALUES}){only}",
    )
    g.add_argument(
        "--prior",
        choices=PRIORS,
        default=PRIORS[0] if defaults else None,
        help=f"prior over the weight vectors ({PRIORS[0]}){only}",
    )
    return g


def add_costmap_options(parser, group) -> None:
    """The options of the commands that write a costmap and its risk layers (``fit``,
    ``ask``): ``--epsilon`` (in the model ``group``), ``--step-cost`` and ``--alpha``; checked by
    :func:`check_costmap_options`."""
    from rabrl_jax.nav.risk_layers import DEFAULT_ALPHA

    group.add_argument(
        "--epsilon",
        type=float,
        default=0.01,
        help="acceptable risk of the entropy rule: flag a terrain whose normalised entropy "
        "is >= 1 - epsilon (0.01)",
    )
    parser.add_argument("--step-cost", type=float, default=None, help="c (default: from the bound)")
    parser.add_argument(
        "--alpha",
        type=float,
        default=DEFAULT_ALPHA,
        help=f"CVaR level in (0, 1] of the costmap_cvar layer ({DEFAULT_ALPHA:g})",
    )


def check_costmap_options(args) -> Model:
    """Check the model options and those of :func:`add_costmap_options` (before any work);
    returns the :class:`Model`."""
    model = model_from_args(args)
    check_epsilon(args.epsilon)
    check_alpha(args.alpha)
    if args.step_cost is not None and not math.isfinite(args.step_cost):
        raise ValueError(f"--step-cost must be finite, got {args.step_cost}")
    return model


def add_progress_option(parser) -> None:
    """``--no-progress``: no progress notes or bars on stderr."""
    parser.add_argument("--no-progress", action="store_true", help="no progress notes or bars")


@dataclasses.dataclass(frozen=True)
class Model:
    """The model options of a command, checked.

    Attributes:
      values: ``[K]`` the value set ``W``, distinct, in the order given.
      beta: demonstrator confidence (``None`` for commands that take several).
      prior: one of :data:`PRIORS`.
    """

    values: np.ndarray
    beta: float | None
    prior: str

    def log_prior(self):
        """The prior object of :mod:`rabrl_jax.engine.priors` named by :attr:`prior`."""
        from rabrl_jax.engine import priors

        return priors.modified_uniform() if self.prior == "modified-uniform" else priors.uniform()


def model_from_args(args) -> Model:
    """Check ``--beta``, ``--values`` and ``--prior`` (before any work).

    Raises:
      ValueError: naming the option: a negative or non-finite beta, a malformed value list,
        fewer than two or repeated values.
    """
    beta = getattr(args, "beta", None)
    if beta is not None and not (math.isfinite(beta) and beta >= 0):
        raise ValueError(f"--beta must be >= 0, got {beta}")
    text = args.values if args.values is not None else DEFAULT_VALUES
    values = parse_numbers(text, "--values", min_count=2, ranges=False)
    if np.unique(values).size != values.size:
        raise ValueError(f"bad --values {text!r}: the values must be distinct")
    prior = getattr(args, "prior", None) or PRIORS[0]
    return Model(values, None if beta is None else float(beta), prior)


def check_epsilon(value: float, name: str = "--epsilon") -> float:
    """``value`` if it is in ``[0, 1]``: the entropy rule's acceptable risk (§5)."""
    if not (0.0 <= value <= 1.0):
        raise ValueError(f"{name} must be in [0, 1], got {value}")
    return value


def check_alpha(value: float, name: str = "--alpha") -> float:
    """``value`` if it is in ``(0, 1]``: a CVaR level."""
    if not (0.0 < value <= 1.0):
        raise ValueError(f"{name} must be in (0, 1], got {value}")
    return value


def note(args, text: str) -> None:
    """A progress note ``rabrl COMMAND: text`` on stderr (none with ``--no-progress``)."""
    if getattr(args, "no_progress", False):
        return
    print(f"rabrl {args.command}: {text}", file=sys.stderr, flush=True)


def fit_posterior(
    scen,
    model: Model,
    *,
    args=None,
    step_cost: float | None = None,
    max_seconds: float | None = None,
):
    """The exact posterior of a scenario's demonstrations under ``model`` (§3-4).

    With ``args`` (the command's), a note says what is being fitted, and a posterior
    estimated to take longer than :data:`PROGRESS_SECONDS` shows its estimate and a progress
    bar (unless ``--no-progress``).

    Raises:
      ValueError: a scenario without demonstrations, or an estimate over ``max_seconds``.
    """
    import rabrl_jax as rj
    from rabrl_jax.engine import budget

    if not scen.demos:
        raise ValueError(f"the scenario {scen.name} has no demonstrations to fit")
    space = rj.RewardSpace(model.values, scen.mdp.num_features)
    bar = False
    if args is not None:
        est = rj.estimate_sweep(
            scen.mdp, list(scen.demos), space, betas=[model.beta], step_cost=step_cost
        )
        bar = est.seconds > PROGRESS_SECONDS and not getattr(args, "no_progress", False)
        what = f"the exact posterior over {space.size} weight vectors"
        note(args, f"{what} ({est.summary()})" if bar else f"{what} ...")
    return rj.discrete_posterior(
        scen.mdp,
        list(scen.demos),
        space,
        beta=model.beta,
        prior=model.log_prior(),
        step_cost=step_cost,
        progress=bar,
        max_seconds=budget.DEFAULT_MAX_SECONDS if max_seconds is None else max_seconds,
    )


def parse_cell(text: str, name: str) -> tuple[int, int]:
    """``"12,30"`` -> ``(12, 30)``.

    Raises:
      ValueError: on anything but two integers.
    """
    parts = str(text).split(",")
    try:
        if len(parts) != 2:
            raise ValueError
        return int(parts[0]), int(parts[1])
    except ValueError:
        raise ValueError(f"bad --{name} {text!r}: use ROW,COL (two integers)") from None


def cell_centres(mdp, cells) -> np.ndarray:
    """``[T, 2]`` cells -> ``[T, 2]`` ``(x, y)`` of the cell centres in metres."""
    c = np.asarray(cells, np.float64).reshape(-1, 2)
    x0, y0 = mdp.origin
    return np.stack(
        [x0 + (c[:, 1] + 0.5) * mdp.resolution, y0 + (c[:, 0] + 0.5) * mdp.resolution], 1
    )


def write_path_csv(path, cells) -> Path:
    """Write ``[T, 2]`` cells as a ``row,col`` CSV with a header (what ``rabrl check`` and the
    scenario loader read)."""
    import csv

    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["row", "col"])
        w.writerows(np.asarray(cells).tolist())
    return out


def write_costmap_files(out, mdp, post, weights, values, *, alpha: float, bins=None):
    """``out/costmap.{pgm,yaml}`` of ``weights`` (unknown cells priced as a flagged feature,
    §7) and beside it the posterior's risk layers ``out/costmap_cvar`` and
    ``out/costmap_uncertainty`` (:func:`rabrl_jax.nav.risk_layers.save_risk_layers`), in the
    nav2 raw encoding, as ``rabrl fit`` writes them.

    Args:
      post: a :class:`rabrl_jax.Posterior` (or an MCMC result with ``bins``).
      values: ``[K]`` the value set ``W`` (its maximum is the costmap's reference).

    Returns:
      ``(costmap yaml, cvar yaml, uncertainty yaml, number of unknown cells)``.
    """
    from rabrl_jax.nav.costmap import costmap, unobserved
    from rabrl_jax.nav.costmap_files import save_costmap
    from rabrl_jax.nav.risk_layers import save_risk_layers

    values = np.asarray(values, np.float64)
    weights = np.asarray(weights, np.float64)
    unknown = unobserved(mdp)
    cost = costmap(
        mdp,
        weights,
        c_min=1.0,
        reference=float(values.max()),
        unknown=unknown,
        unknown_reward=float(min(values.min(), weights.min())),  # as a flagged feature
    )
    ypath = save_costmap(
        Path(out) / "costmap", cost, mdp.passable_np, mdp.resolution, mdp.origin, unknown=unknown
    )
    y_cvar, y_unc = save_risk_layers(out, mdp, post, alpha=alpha, unknown=unknown, bins=bins)
    return ypath, y_cvar, y_unc, int(unknown.sum())


FIT_FILES = (
    "costmap.yaml",
    "costmap.pgm",
    "costmap_cvar.yaml",
    "costmap_cvar.pgm",
    "costmap_uncertainty.yaml",
    "costmap_uncertainty.pgm",
    "weights.yaml",
)
"""The files :func:`write_fit_outputs` writes into its folder."""


def check_fit_outputs(out, scen, name: str = "--out") -> None:
    """Refuse an output folder where :func:`write_fit_outputs` would replace one of the
    scenario's own files (:func:`rabrl_jax.cli.args.check_not_input`)."""
    from rabrl_jax.cli.args import check_not_input

    check_not_input([Path(out) / f for f in FIT_FILES], scen, name)


def write_fit_outputs(
    out, scen, post, weights, ent, values, *, args, step_cost: float, meta: dict, bins=None
) -> None:
    """What ``rabrl fit`` and ``rabrl ask`` write: the costmap and its risk layers
    (:func:`write_costmap_files`) and ``out/weights.yaml``; prints what it wrote.

    Args:
      scen: the :class:`~rabrl_jax.scenarios.Scenario`.
      post: a :class:`rabrl_jax.Posterior` (or an MCMC result with ``bins``).
      weights, ent: ``[D]`` the costmap's weights and the features' entropies.
      values: ``[K]`` the value set ``W``.
      args: the command's arguments (``--beta``, ``--epsilon``, ``--alpha``).
      step_cost: the step cost ``c`` of the fit.
      meta: the command's own entries of ``weights.yaml`` (``method``, ``prior``, ...), after
        the common ones and before ``unknown_cells`` and ``cvar_alpha``.
    """
    import yaml

    ypath, y_cvar, y_unc, n_unknown = write_costmap_files(
        out, scen.mdp, post, weights, values, alpha=args.alpha, bins=bins
    )
    table = {
        "scenario": scen.name,
        "terrains": list(scen.terrains),
        "weights": [float(w) for w in weights],
        "entropy": [float(h) for h in ent],
        "beta": float(args.beta),
        "epsilon": float(args.epsilon),
        "values": [float(v) for v in values],
        "step_cost": float(step_cost),
        **meta,
        "unknown_cells": n_unknown,
        "cvar_alpha": float(args.alpha),
    }
    (Path(out) / "weights.yaml").write_text(yaml.safe_dump(table, sort_keys=False))
    print(f"wrote {ypath}, {ypath.with_suffix('.pgm')} and {Path(out) / 'weights.yaml'}")
    if n_unknown:
        print(
            f"{n_unknown} passable cell(s) have no terrain (every feature 0): written as "
            "unknown (255), costed at min(W) by the planners"
        )
    print(
        f"wrote the risk layers {y_cvar} (CVaR_{args.alpha:g} of each cell's cost) and "
        f"{y_unc} (entropy of each cell's cost, 0 sure .. 99 maximal), with their images"
    )
