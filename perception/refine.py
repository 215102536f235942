"""Label refinement from demonstrations (§9.2, equations (4.1)-(4.5)).

Abstract labels from an (over-)segmentation are mapped onto the terrains that per-terrain
demonstrations traverse. Noisy labels (high entropy over terrains) are discarded, labels
assigned to the same terrain are merged, and labels without evidence stay unmapped. The
result is a hybrid label set (one channel per terrain that received labels, then one per
unmapped label) whose occupancy maps are the terrain features ``phi`` of the reward model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from perception.refine_counts import ClassCounts, class_counts

__all__ = [
    "ClassCounts",
    "Refinement",
    "class_counts",
    "refine_label_image",
    "refine_labels",
    "refined_channel_names",
    "refined_one_hot",
    "terrain_feature_map",
]


@dataclass(frozen=True, eq=False)
class Refinement:
    """Result of :func:`refine_labels` for ``M`` labels and ``K`` terrains.

    Attributes:
        evidence: ``[M, K]`` traversal evidence (4.1), as given.
        sigma: ``[M, K]`` per-terrain normalised evidence (4.2).
        rho: ``[M, K]`` label noise distribution over terrains (4.3); NaN rows for labels
            without evidence.
        entropy: ``[M]`` normalised entropy ``H(m)`` in ``[0, 1]`` (4.3); NaN without
            evidence.
        has_evidence: ``[M]`` bool, the label has non-zero evidence.
        discarded: ``[M]`` bool, ``H(m) > epsilon``.
        purity: ``[M]`` evidence purity ``max_j rho_j(m)``: the share of the label's
            (normalised) evidence in its best terrain; NaN without evidence.
        doubtful: ``[M]`` bool, kept (not discarded) but with purity below
            ``min_purity``: the evidence splits between terrains, so the label is left
            unmapped instead of being mapped wholesale to one of them.
        adopted: ``[M]`` bool, the label had no or too little evidence (below
            ``min_evidence``) and took the terrain of the nearest terrain prototype in
            feature space (see :func:`refine_labels`, step 7).
        assignment: ``[M]`` int terrain index (4.4), -1 for unmapped or discarded labels.
        epsilon: The acceptable overlap used.
        min_purity: The purity a label needs to be mapped.
        terrain_channels: ``[Kc]`` terrain indices that received at least one label, in
            increasing order; they are the first ``Kc`` output channels.
        unmapped_labels: ``[U]`` label indices kept unmapped (no evidence, or doubtful), in
            increasing order; they are the next ``U`` output channels.
        channel_of_label: ``[M]`` int output channel of each label, -1 if discarded.
        features: ``[Kc + U, F]`` merged feature vectors (4.5) of the output channels, or
            None when no features were given.
        counts: :class:`ClassCounts` when ``label_classes`` were given, else None.
        remote: ``[M]`` bool, a weak label step 7 considered but no terrain prototype lies
            within its reach: left as its evidence gave (unknown without evidence).
        adopt_reach: The reach of step 7 (``adopt_within``, or the calibrated ``m + z s``
            when smaller); NaN without adoption.
        disputed: ``[M]`` bool, a weak label step 8 left unmapped: the ground it lies on is
            shared mostly with other terrains' labels than the one its weak evidence or
            its features named; None without step 8.
    """

    evidence: np.ndarray
    sigma: np.ndarray
    rho: np.ndarray
    entropy: np.ndarray
    has_evidence: np.ndarray
    discarded: np.ndarray
    purity: np.ndarray
    doubtful: np.ndarray
    adopted: np.ndarray
    assignment: np.ndarray
    epsilon: float
    min_purity: float
    terrain_channels: np.ndarray
    unmapped_labels: np.ndarray
    channel_of_label: np.ndarray
    features: np.ndarray | None
    counts: ClassCounts | None
    remote: np.ndarray | None = None
    adopt_reach: float = float("nan")
    disputed: np.ndarray | None = None

    @property
    def n_labels(self) -> int:
        """Number of input labels ``M``."""
        return int(self.evidence.shape[0])

    @property
    def n_terrains(self) -> int:
        """Number of terrains ``K``."""
        return int(self.evidence.shape[1])

    @property
    def n_channels(self) -> int:
        """Number of output channels ``D = Kc + U``."""
        return int(len(self.terrain_channels) + len(self.unmapped_labels))

    @property
    def mapped(self) -> np.ndarray:
        """``[M]`` bool, the label was assigned to a terrain."""
        return self.assignment >= 0

    @property
    def unmapped(self) -> np.ndarray:
        """``[M]`` bool, the label is kept as it is: no evidence, doubtful or disputed."""
        return _unmapped(self.has_evidence, self.doubtful, self.disputed, self.adopted)


def _unmapped(has_evidence, doubtful, disputed, adopted) -> np.ndarray:
    """``[M]`` bool, labels kept as they are: without evidence, doubtful or disputed (``None``:
    none), and not adopted."""
    d = np.zeros_like(doubtful) if disputed is None else disputed
    return (~has_evidence | doubtful | d) & ~adopted


def _check_evidence(evidence: np.ndarray) -> np.ndarray:
    e = np.asarray(evidence)
    if e.ndim != 2:
        raise ValueError(f"evidence must be [M labels, K terrains], got shape {e.shape}")
    if e.shape[0] < 1 or e.shape[1] < 1:
        raise ValueError(f"evidence must have at least one label and terrain, got {e.shape}")
    if not (np.issubdtype(e.dtype, np.number) or e.dtype == bool):
        raise ValueError(f"evidence must be numeric, got dtype {e.dtype}")
    e = e.astype(float)
    if not np.all(np.isfinite(e)):
        raise ValueError("evidence must be finite (no NaN or inf)")
    if np.any(e < 0):
        raise ValueError("evidence must be non-negative")
    empty = np.flatnonzero(e.sum(axis=0) == 0)
    if empty.size:
        raise ValueError(
            f"terrains {empty.tolist()} have no evidence for any label; every terrain needs "
            "a demonstration through labelled cells (§9.2)"
        )
    return e


def _entropy(rho: np.ndarray, k: int) -> np.ndarray:
    """Normalised Shannon entropy (4.3) of each row of ``rho`` ``[M, K]``."""
    if k == 1:
        return np.where(np.isnan(rho[:, 0]), np.nan, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        terms = np.where(rho > 0, rho * np.log2(np.where(rho > 0, rho, 1.0)), 0.0)
    h = -terms.sum(axis=1) / np.log2(k)
    h = np.clip(h, 0.0, 1.0) + 0.0  # + 0.0 turns -0.0 into 0.0
    return np.where(np.isnan(rho[:, 0]), np.nan, h)


def refine_labels(
    evidence: np.ndarray,
    epsilon: float,
    features: np.ndarray | None = None,
    label_classes: Sequence[int] | np.ndarray | None = None,
    class_names: Sequence[str] | None = None,
    min_purity: float = 0.0,
    min_evidence: float = 0.0,
    adopt_within: float | None = None,
    distance=None,
    adopt_mapped: bool = True,
    no_adopt: np.ndarray | None = None,
    adopt_z: float | None = None,
    colocation: np.ndarray | None = None,
    min_colocated: float | None = None,
    prototype_distance=None,
    prototype_match=None,
    max_match: float | None = None,
) -> Refinement:
    """Refine abstract labels with per-terrain traversal evidence (§9.2).

    Steps, for label ``m`` and terrain ``j``:

    1. ``evidence_j(m)`` as given (4.1).
    2. ``sigma_j(m) = evidence_j(m) / sum_m' evidence_j(m')`` (4.2).
    3. ``rho(m) = sigma(m) / sum_j sigma_j(m)`` and ``H(m) = -sum_j rho_j log2 rho_j /
       log2 K`` (4.3); undefined (NaN) for a label with no evidence. With ``K = 1`` every
       label with evidence has ``H = 0``.
    4. Discard labels with ``H(m) > epsilon``.
    5. Assign each remaining label with evidence to ``argmax_j sigma_j(m)`` (4.4); ties go
       to the lowest terrain index. Labels of the same terrain merge; their feature vector
       is the mean of theirs weighted by their evidence for that terrain,
       ``evidence_j(m)`` (4.5). Labels with no evidence stay unmapped.
    6. Beyond the source: a kept label whose purity ``max_j rho_j(m)`` is below
       ``min_purity`` (its evidence splits between terrains, e.g. 49 / 45) is not mapped
       wholesale to its best terrain: it stays unmapped, a channel of its own (0 keeps
       the source's rule).
    7. Beyond the source, with ``adopt_within`` (needs ``features``): a label with less
       total evidence than ``min_evidence`` trajectory states, or none, is weak (a label
       beside the route that only touches a demonstration's cells, or one it never
       reaches). The terrain prototypes are the evidence-weighted means (4.5) of the labels
       mapped on enough evidence; a weak label whose nearest prototype ``j`` lies within
       ``d(f_m, proto_j) <= adopt_within`` (``distance``, Euclidean by default) takes
       terrain ``j`` (``adopted``). A weak label no prototype is near keeps what its
       evidence gave (mapped, split or discarded; unmapped without evidence). With
       ``adopt_mapped=False`` only weak labels that step 5-6 left unmapped (no evidence,
       split or discarded) are adopted: a weak label whose evidence agrees with itself
       keeps its terrain; one whose evidence says nothing takes the features' terrain.
       Labels marked in ``no_adopt`` (e.g. those mostly above the horizon: sky, and what
       stands up from the ground) are never adopted. With ``adopt_z`` the reach is also
       calibrated from the data: each strong label ``i`` of terrain ``a(i)`` lies at
       ``r_i = d(f_i, proto_a(i))`` from its own prototype; with ``m`` and ``s`` the mean and
       standard deviation of the ``r_i`` over all strong labels (how far a demonstrated
       terrain's labels stray from it), a weak label is adopted only within
       ``min(adopt_within, m + adopt_z * s)``. A label farther from every demonstrated
       terrain than their own labels are (a terrain seen beside the route but never
       driven) stays unknown instead of being painted as the nearest known terrain.
       With ``prototype_match`` and ``max_match``, a weak label is adopted only when it
       also lies within ``max_match`` times the spread of the prototype's own labels at
       the ranges both were seen at (:func:`perception.range_features.prototype_match`):
       a label seen at the same range as a terrain's labels and farther from them than
       they lie from each other is another terrain (unknown); one never seen at their
       range is not tested.
    8. Beyond the source, with ``colocation`` ``C [M, M]`` (how much map ground two labels
       share, :func:`perception.evidence.label_colocation`) and ``min_colocated``: the
       ground itself is a second witness for a weak label mapped to terrain ``j`` (on its
       weak evidence, or adopted in step 7). Of the ground it shares with strong labels,
       the share shared with terrain ``j``'s, ``c_j(m) = sum_{s strong, a(s) = j} C[m, s] /
       sum_{s strong} C[m, s]``, is what the map says; a label with ``c_j(m) <
       min_colocated`` lies mostly where other terrains' labels lie (a band beside the
       route, or a terrain never driven that looks like a driven one): its two witnesses
       disagree, so it is not mapped wholesale to ``j`` but stays unmapped (``disputed``).
       A weak label that shares no ground with any strong label keeps its terrain.

    Args:
        evidence: ``[M, K]`` non-negative traversal evidence; every terrain column needs
            some evidence.
        epsilon: Acceptable overlap in ``[0, 1]``.
        features: Optional ``[M, F]`` finite label feature vectors.
        label_classes: Optional ``[M]`` ground-truth class of each label (-1 for labels of
            no class, e.g. noise), for the count table.
        class_names: Names of the classes ``0..C-1`` (default ``"class i"``).
        min_purity: Purity in ``[0, 1]`` a label needs to be mapped (step 6).
        min_evidence: Evidence (trajectory states, >= 0) below which a label is weak.
        adopt_within: Distance within which a weak label takes the nearest terrain
            prototype (step 7); None: no adoption.
        distance: ``d(a, b)`` of feature vectors along the last axis, broadcasting.
        adopt_mapped: Whether weak labels mapped on their own evidence are adopted too.
        no_adopt: Optional ``[M]`` bool, labels step 7 leaves as they are.
        adopt_z: Standard deviations (>= 0) of the calibrated reach of step 7; None: the
            reach is ``adopt_within`` alone.
        colocation: Optional ``[M, M]`` non-negative label co-location (step 8).
        min_colocated: Share in ``[0, 1]`` of its co-location with strong labels a weak
            label needs with its own terrain's (step 8); None: no step 8.
        prototype_distance: Optional ``d(weights [J, M]) -> [M, J]``, the labels' distances
            to the prototypes of step 7 given as weights over the labels, in place of
            ``distance`` of ``features`` (e.g. compared at each range,
            :func:`perception.range_features.prototype_distance`).
        prototype_match: Optional ``r(weights [J, M]) -> [M, J]``, the labels' distances to
            the prototypes of step 7 in units of their own labels' spread at the same
            range (NaN: not comparable), :func:`perception.range_features.prototype_match`.
        max_match: The largest ``prototype_match`` ratio at which a weak label is adopted
            (> 0); None: no such test.

    Returns:
        The :class:`Refinement`.
    """
    e = _check_evidence(evidence)
    eps = float(epsilon)
    if not (np.isfinite(eps) and 0.0 <= eps <= 1.0):
        raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
    if not (np.isfinite(min_purity) and 0.0 <= min_purity <= 1.0):
        raise ValueError(f"min_purity must be in [0, 1], got {min_purity}")
    m, k = e.shape
    sigma = e / e.sum(axis=0, keepdims=True)  # (4.2)
    total = sigma.sum(axis=1, keepdims=True)
    has_ev = total[:, 0] > 0
    with np.errstate(invalid="ignore", divide="ignore"):
        rho = np.where(has_ev[:, None], sigma / np.where(has_ev[:, None], total, 1.0), np.nan)
    entropy = _entropy(rho, k)  # (4.3)
    discarded = has_ev & (entropy > eps)
    purity = np.where(has_ev, np.nanmax(np.where(has_ev[:, None], rho, 0.0), axis=1), np.nan)
    doubtful = has_ev & ~discarded & (purity < float(min_purity))
    keep = has_ev & ~discarded & ~doubtful
    assignment = np.where(keep, np.argmax(sigma, axis=1), -1)  # (4.4)
    adopted, remote, reach = np.zeros(m, dtype=bool), np.zeros(m, dtype=bool), float("nan")
    weak = ~has_ev | (e.sum(axis=1) < float(min_evidence))
    strong = keep & ~weak  # steps 7 and 8 add or remove only weak labels: strong stays
    if adopt_within is not None:
        na = np.zeros(m, dtype=bool) if no_adopt is None else np.asarray(no_adopt)
        if na.shape != (m,) or na.dtype != bool:
            raise ValueError(f"no_adopt must be [M={m}] bool, got {na.shape} {na.dtype}")
        cand = (weak if adopt_mapped else weak & ~keep) & ~na
        match = None if max_match is None else (prototype_match, max_match)
        adopted, target, reach = _adopt(
            e, features, strong, assignment, cand, adopt_within, distance, adopt_z,
            prototype_distance, match,
        )  # fmt: skip
        remote = cand & ~adopted
        assignment = np.where(adopted, target, assignment)
        keep, doubtful, discarded = keep | adopted, doubtful & ~adopted, discarded & ~adopted
    disputed = None
    if min_colocated is not None:
        disputed = _disputed(colocation, strong, assignment, keep & weak, min_colocated)
        assignment = np.where(disputed, -1, assignment)
        keep, adopted = keep & ~disputed, adopted & ~disputed

    dis = np.zeros(m, dtype=bool) if disputed is None else disputed
    terrain_channels = np.unique(assignment[keep]).astype(np.int64)
    unmapped_labels = np.flatnonzero(_unmapped(has_ev, doubtful, dis, adopted)).astype(np.int64)
    channel_of_label = np.full(m, -1, dtype=np.int64)
    channel_of_label[keep] = np.searchsorted(terrain_channels, assignment[keep])
    channel_of_label[unmapped_labels] = len(terrain_channels) + np.arange(len(unmapped_labels))

    merged = None
    if features is not None:
        merged = _merged_features(e, features, assignment, terrain_channels, unmapped_labels)

    counts = None
    if label_classes is not None:
        counts = class_counts(
            assignment, discarded, (has_ev & ~doubtful & ~dis) | adopted, label_classes,
            class_names,
        )  # fmt: skip

    return Refinement(
        evidence=e,
        sigma=sigma,
        rho=rho,
        entropy=entropy,
        has_evidence=has_ev,
        discarded=discarded,
        purity=purity,
        doubtful=doubtful,
        adopted=adopted,
        assignment=assignment.astype(np.int64),
        epsilon=eps,
        min_purity=float(min_purity),
        terrain_channels=terrain_channels,
        unmapped_labels=unmapped_labels,
        channel_of_label=channel_of_label,
        features=merged,
        counts=counts,
        remote=remote,
        adopt_reach=reach,
        disputed=disputed,
    )


def _disputed(colocation, strong, assignment, weak, min_colocated: float) -> np.ndarray:
    """Step 8 of :func:`refine_labels`: ``[M]`` bool, the ``weak`` mapped labels whose
    co-location with the ``strong`` labels of their own terrain is below ``min_colocated``
    of their co-location with all strong labels (none when they share no ground)."""
    m = assignment.shape[0]
    if colocation is None:
        raise ValueError("min_colocated needs the labels' colocation")
    if not (np.isfinite(min_colocated) and 0.0 <= min_colocated <= 1.0):
        raise ValueError(f"min_colocated must be None or in [0, 1], got {min_colocated}")
    c = np.asarray(colocation, dtype=float)
    if c.shape != (m, m) or not np.all(np.isfinite(c)) or np.any(c < 0):
        raise ValueError(f"colocation must be finite, non-negative [M={m}, M], got {c.shape}")
    to_strong = c[:, strong]  # [M, S]
    total = to_strong.sum(axis=1)
    own = (to_strong * (assignment[strong][None, :] == assignment[:, None])).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(total > 0, own / np.where(total > 0, total, 1.0), 1.0)
    return weak & (assignment >= 0) & (share < float(min_colocated))


def _merged_features(e, features, assignment, terrain_channels, unmapped_labels) -> np.ndarray:
    """``[C, F]`` feature vector of each refined channel: a terrain's is the mean of its
    labels' weighted by their evidence for it (4.5), an unmapped label's its own."""
    m = e.shape[0]
    f = np.asarray(features, dtype=float)
    if f.ndim != 2 or f.shape[0] != m:
        raise ValueError(f"features must be [M={m}, F], got shape {f.shape}")
    if not np.all(np.isfinite(f)):
        raise ValueError("features must be finite")
    merged = np.zeros((len(terrain_channels) + len(unmapped_labels), f.shape[1]))
    for c, j in enumerate(terrain_channels):  # (4.5)
        members = np.flatnonzero(assignment == j)
        w = e[members, j]
        if not w.sum() > 0:  # only adopted labels without evidence on j
            w = np.ones(len(members))
        merged[c] = (w[:, None] * f[members]).sum(axis=0) / w.sum()
    merged[len(terrain_channels) :] = f[unmapped_labels]
    return merged


def _adopt(
    e, features, strong, assignment, weak, within: float, distance, z=None, pd=None, match=None
):
    """Step 7 of :func:`refine_labels`: ``(adopted [M] bool, terrain [M] int, reach)`` of the
    weak labels whose nearest terrain prototype (evidence-weighted mean (4.5) of the
    ``strong`` labels mapped to it) lies within the reach: ``within``, or with ``z`` the
    strong labels' own spread ``m + z s`` when smaller; with ``match`` ``(prototype_match,
    max_match)``, only those within ``max_match`` of it (NaN: not tested)."""
    if features is None:
        raise ValueError("adopt_within needs the labels' features")
    if np.isnan(within) or within < 0:
        raise ValueError(f"adopt_within must be >= 0 (inf: the nearest prototype), got {within}")
    if z is not None and not (np.isfinite(z) and z >= 0):
        raise ValueError(f"adopt_z must be None or finite and >= 0, got {z}")
    if match is not None and (match[0] is None or not (np.isfinite(match[1]) and match[1] > 0)):
        raise ValueError(f"max_match needs prototype_match and must be > 0, got {match[1]}")
    f = np.asarray(features, dtype=float)
    if f.ndim != 2 or f.shape[0] != e.shape[0] or not np.all(np.isfinite(f)):
        raise ValueError(f"features must be finite [M={e.shape[0]}, F], got shape {f.shape}")
    terrains = np.unique(assignment[strong])
    m = e.shape[0]
    adopted, target = np.zeros(m, dtype=bool), np.full(m, -1, dtype=np.int64)
    if terrains.size == 0 or not weak.any():
        return adopted, target, float(within)
    sels = [np.flatnonzero(strong & (assignment == j)) for j in terrains]
    weights = np.zeros((terrains.size, m))
    for i, (j, sel) in enumerate(zip(terrains, sels, strict=True)):
        weights[i, sel] = e[sel, j] / e[sel, j].sum()
    if pd is not None:
        d = np.asarray(pd(weights), dtype=float)
    else:
        protos = np.stack(
            [
                (e[sel, j][:, None] * f[sel]).sum(axis=0) / e[sel, j].sum()
                for j, sel in zip(terrains, sels, strict=True)
            ]
        )
        if distance is None:
            d = np.sqrt(((f[:, None, :] - protos[None]) ** 2).sum(axis=-1))
        else:
            d = np.asarray(distance(f[:, None, :], protos[None]), dtype=float)
    best = np.argmin(d, axis=1)
    reach, near = float(within), d[np.arange(m), best]
    if z is not None:
        own = d[strong, np.searchsorted(terrains, assignment[strong])]
        reach = min(reach, float(own.mean() + float(z) * own.std()))
    adopted = weak & (near <= reach)
    if match is not None:
        r = np.asarray(match[0](weights), dtype=float)[np.arange(m), best]
        adopted &= ~(r > float(match[1]))  # NaN: never seen at the prototype's range
    target[adopted] = terrains[best[adopted]]
    return adopted, target, reach


def refined_channel_names(
    refinement: Refinement,
    terrain_names: Sequence[str] | None = None,
    label_names: Sequence[str] | None = None,
) -> list[str]:
    """Names of the ``D`` output channels: terrains, then unmapped labels."""
    if terrain_names is None:
        terrain_names = [f"terrain {j}" for j in range(refinement.n_terrains)]
    if label_names is None:
        label_names = [f"label {m}" for m in range(refinement.n_labels)]
    if len(terrain_names) != refinement.n_terrains or len(label_names) != refinement.n_labels:
        raise ValueError("terrain_names / label_names do not match the refinement")
    return [str(terrain_names[j]) for j in refinement.terrain_channels] + [
        f"unmapped {label_names[m]}" for m in refinement.unmapped_labels
    ]


def refine_label_image(label_image: np.ndarray, refinement: Refinement) -> np.ndarray:
    """Apply the refinement to a label image.

    Args:
        label_image: ``[h, w]`` (or any shape) int labels in ``[0, M)``; negative values are
            unlabelled.
        refinement: The :class:`Refinement`.

    Returns:
        Same-shape int64 image of output channel indices (terrain channels first, then the
        unmapped labels); -1 for discarded or unlabelled pixels.
    """
    lab = np.asarray(label_image)
    if not np.issubdtype(lab.dtype, np.integer):
        raise ValueError(f"label image must be integer, got dtype {lab.dtype}")
    if lab.size and lab.max() >= refinement.n_labels:
        raise ValueError(f"label {lab.max()} out of range for {refinement.n_labels} labels")
    out = np.full(lab.shape, -1, dtype=np.int64)
    ok = lab >= 0
    out[ok] = refinement.channel_of_label[lab[ok]]
    return out


def refined_one_hot(label_image: np.ndarray, refinement: Refinement) -> np.ndarray:
    """One-hot refined label image ``[h, w, D]`` float (all zero where discarded)."""
    ch = refine_label_image(label_image, refinement)
    out = np.zeros((*ch.shape, refinement.n_channels))
    ok = ch >= 0
    out[ok, ch[ok]] = 1.0
    return out


def terrain_feature_map(
    label_grids: np.ndarray, refinement: Refinement, reduce: str = "sum"
) -> np.ndarray:
    """Apply the refinement to projected per-label grids: terrain feature maps ``[H, W, D]``.

    Channel ``c`` combines the grids of the labels merged into it (discarded labels are
    dropped), so with :func:`perception.evidence.label_shares` input a terrain channel is the
    share of the cell's hits from labels of that terrain, and with boolean
    :func:`perception.evidence.label_occupancy` input (``reduce="max"``) it says whether the
    cell holds any of them. This is the ``phi`` of §1.

    Args:
        label_grids: ``[M, H, W]`` per-label occupancy (bool or float).
        refinement: The :class:`Refinement`.
        reduce: ``"sum"`` or ``"max"`` over the labels of a channel.

    Returns:
        ``[H, W, D]`` float, channels last.
    """
    g = np.asarray(label_grids)
    if g.ndim != 3 or g.shape[0] != refinement.n_labels:
        raise ValueError(f"label_grids must be [M={refinement.n_labels}, H, W], got {g.shape}")
    if reduce not in ("sum", "max"):
        raise ValueError(f"reduce must be 'sum' or 'max', got {reduce!r}")
    g = g.astype(float)
    if not np.all(np.isfinite(g)):
        raise ValueError("label_grids must be finite")
    out = np.zeros((*g.shape[1:], refinement.n_channels))
    for m in range(refinement.n_labels):
        c = refinement.channel_of_label[m]
        if c < 0:
            continue
        if reduce == "sum":
            out[..., c] += g[m]
        else:
            np.maximum(out[..., c], g[m], out=out[..., c])
    return out
