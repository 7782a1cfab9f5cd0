"""Time-warped keypoint MSE: dynamic time warping between two keypoint tracks.

The fixed-index keypoint MSE (:mod:`posekit.evaluation`) compares step ``t`` with reference
frame ``min(t, T-1)``, so a policy that moves like the reference but a few frames late scores
a large error. :func:`dtw_mse` scores the same two tracks after aligning them in time.

Definition. A track of ``n`` frames of ``K`` keypoints x 2 coordinates is flattened to ``n``
points in ``D = 2K`` dimensions: ``a_0..a_{n-1}`` (the policy's) and ``b_0..b_{m-1}`` (the
reference's). dtaidistance's DTW (its C implementation, ``dtw_ndim.warping_path`` with
``use_c=True``; no window, no pruning, its default squared-Euclidean inner distance) finds the
warping path ``P = ((i_1, j_1), ..., (i_L, j_L))`` from ``(0, 0)`` to ``(n-1, m-1)`` in steps
of ``(1, 0)``, ``(0, 1)`` or ``(1, 1)`` that minimises the sum ``S(P) = sum ||a_i - b_j||^2``
over its pairs. The time-warped MSE is the mean over the path's ``L`` pairs of the mean over
the ``D`` coordinates of ``(a_i - b_j)^2``::

    dtw_mse = S(P) / (L * D)

It is in the units of the fixed-index MSE (m^2) and is 0 for a track equal to the reference.

What holds. For tracks of equal length ``n`` (as in the clean evaluation, which compares an
episode with the reference frames the fixed-index MSE uses), the diagonal is a path with sum
``n * D * keypoint_mse``; the optimal path's sum is at most that and its length ``L`` is at
least ``n``, so ``dtw_mse <= keypoint_mse`` (up to float rounding), with equality when the
path DTW returns is the diagonal. DTW minimises the sum, not the mean: ``dtw_mse`` is the mean
along the sum-optimal path, which a longer path of smaller mean cost can undercut, so it is
not the smallest mean over all paths.

Example (1-D, 3 frames: the ``z`` coordinate is 0 in both, so ``D = 2``):

    >>> import numpy as np
    >>> a = np.array([[[0.0, 0.0]], [[1.0, 0.0]], [[3.0, 0.0]]])  # (3, 1, 2)
    >>> b = np.array([[[0.0, 0.0]], [[3.0, 0.0]], [[3.0, 0.0]]])
    >>> dtw_mse(a, b)  # path (0,0) (1,0) (2,1) (2,2): sum 1, L = 4, D = 2
    0.125
    >>> round(float(np.mean((a - b) ** 2)), 6)  # the fixed-index MSE: (1 - 3)^2 / (3 * 2)
    0.666667
"""

from __future__ import annotations

import numpy as np
from dtaidistance import dtw_ndim

from posekit.errors import PosekitError

__all__ = ["dtw_mse", "warping_path"]


def _flat(track: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(track, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise PosekitError(f"{name} must be a (frames, K, 2) array of keypoints, got {arr.shape}")
    if not np.isfinite(arr).all():
        frame = int(np.argwhere(~np.isfinite(arr))[0, 0])
        raise PosekitError(f"{name} has a non-finite coordinate at frame {frame}")
    return np.ascontiguousarray(arr.reshape(arr.shape[0], -1))


def warping_path(track: np.ndarray, reference: np.ndarray) -> list[tuple[int, int]]:
    """The sum-optimal DTW path between ``(n, K, 2)`` and ``(m, K, 2)`` tracks: pairs
    ``(i, j)`` of a track frame and a reference frame, from ``(0, 0)`` to ``(n-1, m-1)``.

    Computed by dtaidistance's C implementation (``use_c=True`` raises if the compiled
    extension is missing rather than falling back to Python).
    """
    a, b = _flat(track, "track"), _flat(reference, "reference")
    if a.shape[1] != b.shape[1]:
        raise PosekitError(
            f"track has {a.shape[1] // 2} keypoints, reference {b.shape[1] // 2}: they must match"
        )
    path = dtw_ndim.warping_path(a, b, use_c=True)
    return [(int(i), int(j)) for i, j in path]


def dtw_mse(track: np.ndarray, reference: np.ndarray) -> float:
    """Time-warped keypoint MSE of ``track`` ``(n, K, 2)`` against ``reference`` ``(m, K, 2)``
    (``n != m`` allowed): the mean over the DTW path's pairs ``(i, j)`` of the mean over the
    ``2K`` coordinates of ``(track[i] - reference[j])^2`` (see the module docstring)."""
    path = np.asarray(warping_path(track, reference), dtype=np.int64)
    a = np.asarray(track, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    return float(np.mean((a[path[:, 0]] - b[path[:, 1]]) ** 2))
