"""k-means of normalised planning-frame chains into a canonical primitive library (DESIGN §5).

Order of calls: :func:`build_library` (train features, all features) → :class:`Library`.
scikit-learn's seeded k-means finds the clusters; a few plain numpy Lloyd steps then polish the
centres to the exact means of their nearest train members (a fixed point: every train row's
label is its nearest primitive, every primitive the mean of its members), which makes the result
independent of scikit-learn's thread-level summation order. The primitives are finally sorted
by train count (descending), ties by their coordinates, so the library is canonical.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np

from e2eplan.primitives.features import nearest_primitive

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Library:
    """A built library and the labels of every trajectory (planning frame, metres)."""

    primitives: np.ndarray
    """(K, Nλ, 3) primitive chains, sorted by count descending, ties by coordinates."""
    counts: np.ndarray
    """(K,) int64 number of train rows labelled with each primitive."""
    assignment: np.ndarray
    """(M,) int64 label (nearest primitive) of every row, all splits."""
    squared_distance: np.ndarray
    """(M,) summed squared distance (m²) over the Nλ points of each row to its primitive."""
    inertia: float
    """Σ over train rows of ``squared_distance`` (m²): the k-means objective of the library."""
    polish_iterations: int
    """numpy Lloyd steps run after scikit-learn until the train labels stopped changing."""


def _means(x: np.ndarray, labels: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Mean (K, D) of the rows of x (M, D) per label; an empty cluster keeps its centre."""
    out = centres.copy()
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(len(centres) + 1))
    for k in range(len(centres)):
        members = order[bounds[k] : bounds[k + 1]]
        if len(members):
            out[k] = x[members].mean(axis=0)
    return out


def canonical_order(primitives: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Permutation (K,) sorting by count descending, then lexicographically by the flattened coordinates."""
    flat = primitives.reshape(len(primitives), -1)
    keys = [flat[:, j] for j in range(flat.shape[1] - 1, -1, -1)] + [-counts]
    return np.lexsort(keys)


def kmeans_centres(x_train: np.ndarray, k: int, *, n_init: int, max_iter: int, tol: float, seed: int) -> np.ndarray:
    """scikit-learn k-means (k-means++, Lloyd) of rows (M, D) → centres (K, D); warnings logged as one line each."""
    from sklearn.cluster import KMeans

    km = KMeans(n_clusters=k, init="k-means++", n_init=n_init, max_iter=max_iter, tol=tol, random_state=seed, algorithm="lloyd")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        km.fit(x_train)
    for message in sorted({" ".join(str(w.message).split()) for w in caught}):
        log.warning("build-primitives: k-means: %s", message)
    return np.asarray(km.cluster_centers_, dtype=np.float64)


def build_library(
    features_train: np.ndarray,
    features_all: np.ndarray,
    train_rows: np.ndarray,
    k: int,
    *,
    n_init: int = 10,
    max_iter: int = 300,
    tol: float = 1e-6,
    seed: int = 0,
) -> Library:
    """Cluster train chains (Mt, Nλ, 3) into k primitives and label all chains (M, Nλ, 3).

    ``train_rows`` (Mt,) are the indices of the train chains in ``features_all`` (their counts
    and the inertia come from the final labels of those rows). Requires 1 <= k <= distinct train rows.
    """
    shape = features_train.shape[1:]
    x = np.ascontiguousarray(features_train, dtype=np.float64).reshape(len(features_train), -1)
    if not 1 <= k <= len(x):
        raise ValueError(f"k = {k} must be between 1 and the {len(x)} train rows")
    centres = kmeans_centres(x, k, n_init=n_init, max_iter=max_iter, tol=tol, seed=seed)
    labels, _ = nearest_primitive(x, centres)
    polish = 0
    for polish in range(1, max_iter + 1):
        centres = _means(x, labels, centres)
        new, _ = nearest_primitive(x, centres)
        if np.array_equal(new, labels):
            break
        labels = new
    primitives = centres.reshape((k, *shape))
    counts = np.bincount(labels, minlength=k)
    for _ in range(3):  # exact ties between centres may move a row when the order changes
        primitives = primitives[canonical_order(primitives, counts)]
        assignment, d2 = nearest_primitive(features_all, primitives)
        new_counts = np.bincount(assignment[train_rows], minlength=k)
        if np.all(np.diff(new_counts) <= 0) or np.array_equal(new_counts, counts):
            counts = new_counts
            break
        counts = new_counts
    return Library(
        primitives=primitives,
        counts=counts.astype(np.int64),
        assignment=assignment,
        squared_distance=d2,
        inertia=float(d2[train_rows].sum()),
        polish_iterations=polish,
    )
