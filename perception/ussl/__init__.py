"""Unsupervised semantic scene labeling (USSL) of image streams (§9.5, (4.14)-(4.19)).

A stream-based segmenter that learns the number of labels itself:

1. **Superpixels and features.** Every frame is cut into SLIC superpixels
   (``skimage.segmentation.slic``); each superpixel gets a feature vector from a pluggable
   :class:`FeatureExtractor`. The default, :class:`ColourTextureFeatures`, concatenates the
   mean colour in CIE Lab, per-channel Lab colour histograms and a uniform local binary
   pattern histogram (``skimage.feature.local_binary_pattern``), all computed for every
   superpixel at once with ``np.bincount``. :class:`InvariantFeatures` replaces the Lab
   colour by the rg chromaticity a change of exposure does not move, with Hellinger
   histograms and LBP at two radii, each block compared on its own scale.
2. **Local models.** Sliding windows of ``p`` frames start every ``p / 2`` frames. Within a
   window the superpixels of all its frames are clustered agglomeratively over a region
   adjacency graph (RAG): spatial neighbours within a frame, and between consecutive frames
   each superpixel and the superpixel it overlaps most. The similarity of two clusters is
   ``s(i, j) = 1 / (1 + ||phi_i - phi_j||)`` (4.14) of their pixel-weighted mean features.
   The merge threshold is learned: every cluster keeps a history of nearest-neighbour
   similarities, starting with each superpixel's ``s_nn(i) = max_{j ~ i} s(i, j)`` (4.15);
   its mean is the cluster's threshold (4.16). Adjacent pairs are visited best first and
   merge while their similarity is at least the looser of the two history means, less a
   small ``slack`` (4.17); the merged cluster's history is both histories plus the merge
   similarity (4.18). (Without the slack a superpixel whose nearest neighbour merged
   elsewhere first can never reach its own threshold again and stays a singleton.) Pairs
   across regions that differ fall below both histories and never merge; the clusters of a
   window are its local models. See :func:`agglomerate`.
3. **Global labels.** A graph whose vertices are all local models; two local models of
   overlapping windows are joined by an edge weighted by the number of pixels they share in
   the shared frames. An edge is pruned when its share of the weight is below ``delta`` at
   either end, the share at vertex ``a`` being ``w_ab`` over the total weight of ``a``'s
   edges into ``b``'s window (4.19). Each connected component
   (``scipy.sparse.csgraph.connected_components``) is one global label, whose feature
   vector is the pixel-weighted mean of its local models'. Labels covering less than
   ``min_label_fraction`` of the pixels are folded into the nearest remaining label. With
   ``cluster_z`` (beyond the source), the components are first grouped by average linkage
   of their prototypes, each block on its within-component scale, the merges kept while
   they pass the history test (:func:`cluster_components`, :func:`history_cut`). With
   ``label_z`` (beyond the source), each feature block is scaled by its within-label
   variance (:class:`BlockScaled`, :func:`block_variances`) and labels whose prototypes lie
   within their own members' spread merge (:func:`merge_labels`).
4. **Classification.** Superpixels of new frames (and of the stream itself, see
   :func:`fit_stream`) take the nearest global label in feature space.

Pure numpy / scipy / scikit-image; no ``jax``.
"""

from perception.ussl.features import (
    BlockFeatures,
    BlockScaled,
    ColourTextureFeatures,
    FeatureExtractor,
    InvariantFeatures,
    chi_square,
    feature_distance,
)
from perception.ussl.labels import (
    GlobalGraph,
    block_variances,
    cluster_components,
    global_labels,
    history_cut,
    merge_labels,
    prune_edges,
    seed_components,
)
from perception.ussl.local import LocalModels, agglomerate, similarity, window_starts
from perception.ussl.model import (
    StreamFitter,
    USSLConfig,
    USSLModel,
    USSLResult,
    fit_model,
    fit_stream,
    nearest,
)
from perception.ussl.superpixels import (
    FrameSuperpixels,
    frame_superpixel_pair,
    frame_superpixels,
    rag_edges,
    temporal_edges,
)

__all__ = [
    "BlockFeatures",
    "BlockScaled",
    "ColourTextureFeatures",
    "FeatureExtractor",
    "FrameSuperpixels",
    "GlobalGraph",
    "InvariantFeatures",
    "LocalModels",
    "USSLConfig",
    "USSLModel",
    "USSLResult",
    "StreamFitter",
    "agglomerate",
    "block_variances",
    "chi_square",
    "cluster_components",
    "feature_distance",
    "fit_model",
    "fit_stream",
    "frame_superpixel_pair",
    "frame_superpixels",
    "global_labels",
    "history_cut",
    "merge_labels",
    "nearest",
    "prune_edges",
    "rag_edges",
    "seed_components",
    "similarity",
    "temporal_edges",
    "window_starts",
]
