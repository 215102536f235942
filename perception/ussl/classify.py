"""Labelling superpixels by the nearest global label (§9.5).

See :mod:`perception.ussl` for the method.
"""

from __future__ import annotations

import numpy as np

from perception.ussl.features import feature_distance
from perception.ussl.superpixels import FrameSuperpixels


def nearest(
    extractor, x: np.ndarray, centres: np.ndarray, budget: int = 1 << 17, allowed=None
) -> np.ndarray:
    """Index ``[n]`` of the nearest of ``centres [L, F]`` to each of ``x [n, F]``.

    With ``allowed`` (``[n, L]`` bool, at least one True per row) row ``i`` chooses only
    among the centres ``allowed[i]``.

    Under the extractor's ``distance`` when it has one (:func:`feature_distance`, ``[rows,
    L, F]`` at a time), else the squared Euclidean distance ``||x||^2 - 2 x . c + ||c||^2``
    (``[rows, L]`` at a time). ``rows`` keeps each temporary array near ``budget`` floats
    whatever ``n`` and ``L``, so the memory does not grow with the number of labels a long
    stream finds. Ties go to the lower index.
    """
    x = np.asarray(x, dtype=float)
    c = np.asarray(centres, dtype=float)
    out = np.empty(x.shape[0], dtype=np.int64)
    if c.shape[0] == 0:
        raise ValueError("no centres to choose from")
    custom = getattr(extractor, "distance", None) is not None
    per_row = c.shape[0] * (c.shape[1] if custom else 1)
    rows = max(1, int(budget) // max(per_row, 1))
    cc = (c * c).sum(axis=1)
    for i in range(0, x.shape[0], rows):
        xb = x[i : i + rows]
        if custom:
            d = feature_distance(extractor, xb[:, None, :], c[None])
        else:
            d = (xb * xb).sum(axis=1)[:, None] - 2.0 * xb @ c.T + cc[None, :]
        if allowed is not None:
            d = np.where(allowed[i : i + rows], d, np.inf)
        out[i : i + rows] = np.argmin(d, axis=1)
    return out


def label_band(model, plain: FrameSuperpixels, fine: FrameSuperpixels, band) -> np.ndarray:
    """Label image ``[h, w]``: ``plain``'s superpixels take their nearest label, and the
    pieces of ``fine`` in the band rows ``band = (r0, r1)`` the nearest among the labels of
    the ``plain`` superpixels they overlap and of those superpixels' RAG neighbours."""
    from scipy import sparse

    coarse = model._classify(plain)
    lab = coarse[plain.segments]
    r0, r1 = band
    nf, nc = fine.n, plain.n
    fs, cs = fine.segments[r0:r1].ravel(), plain.segments[r0:r1].ravel()
    ids = np.unique(fs)
    one = np.ones(fs.size, dtype=np.int32)
    overlap = sparse.csr_matrix((one, (fs, cs)), shape=(nf, nc))
    e = plain.edges
    near = sparse.csr_matrix(
        (np.ones(2 * len(e) + nc, dtype=np.int32),
         (np.r_[e[:, 0], e[:, 1], np.arange(nc)], np.r_[e[:, 1], e[:, 0], np.arange(nc)])),
        shape=(nc, nc),
    )  # fmt: skip
    of_label = sparse.csr_matrix(
        (np.ones(nc, dtype=np.int32), (np.arange(nc), coarse)), shape=(nc, model.n_labels)
    )
    allowed = ((overlap[ids] @ near) @ of_label).toarray() > 0
    at_range = model.allowed(fine)
    if at_range is not None:
        both = allowed & at_range[ids]
        allowed = np.where(both.any(axis=1)[:, None], both, allowed)
    lut = np.zeros(nf, dtype=np.int64)
    lut[ids] = nearest(model.extractor, fine.features[ids], model.features, allowed=allowed)
    lab[r0:r1] = lut[fine.segments[r0:r1]]
    return lab
