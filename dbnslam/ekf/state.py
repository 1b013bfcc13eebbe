"""The EKF-SLAM state of eq. (2.16): robot pose, then landmarks in order of first sighting.

``x = [x_r (3), m_1 (2), m_2 (2), ...]`` and its full covariance ``P``.  Storage is a buffer that
doubles when full, so adding a landmark copies the matrix only ``O(log n)`` times over a run;
``mean`` and ``cov`` are views of its leading ``n x n`` block.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.blas import dgemm

__all__ = ["ROBOT", "EKFState"]

#: The robot's rows and columns in the state.
ROBOT = slice(0, 3)


class EKFState:
    """Mean and covariance of ``[x_r, m_1, ..., m_L]`` with an index from landmark id to slice.

    Parameters
    ----------
    pose_mean, pose_cov
        Initial robot pose ``(3,)`` and covariance ``(3, 3)``, global frame.
    capacity
        Initial number of landmarks the buffer holds before it grows.
    """

    def __init__(self, pose_mean, pose_cov, capacity: int = 16):
        self._size = 3
        dim = 3 + 2 * max(capacity, 1)
        self._x = np.zeros(dim)
        self._P = np.zeros((dim, dim))
        self._x[:3] = pose_mean
        self._P[:3, :3] = pose_cov
        self.landmark_ids: list[int] = []
        self._slot: dict[int, int] = {}
        #: The blocks (by id) that hold ``[heading, 0]``, not a position: the heading clones
        #: of :class:`~dbnslam.ekf.cloning.ClonedPoses` (the invariant update's group step
        #: moves them as angles).
        self.heading_ids: set[int] = set()

    # ------------------------------------------------------------------ views

    @property
    def size(self) -> int:
        """``n = 3 + 2 L``."""
        return self._size

    @property
    def mean(self) -> np.ndarray:
        """``(n,)`` view of the state mean."""
        return self._x[: self._size]

    @property
    def cov(self) -> np.ndarray:
        """``(n, n)`` view of the state covariance."""
        return self._P[: self._size, : self._size]

    @property
    def num_landmarks(self) -> int:
        return len(self.landmark_ids)

    def __contains__(self, landmark_id: int) -> bool:
        return landmark_id in self._slot

    def landmark_slice(self, landmark_id: int) -> slice:
        """Rows of landmark ``landmark_id`` in the state."""
        start = self._slot[landmark_id]
        return slice(start, start + 2)

    def landmark_start(self, landmark_id: int) -> int:
        return self._slot[landmark_id]

    def landmark_column(self, landmark_id: int) -> int:
        """Position of a landmark in the landmark order (0 for the first seen)."""
        return (self._slot[landmark_id] - 3) // 2

    def append_landmark(self, landmark_id: int) -> int:
        """Reserve two zeroed rows and columns for a new landmark; return its first row."""
        if landmark_id in self._slot:
            raise KeyError(f"landmark {landmark_id} is in the state already")
        n = self._size
        if n + 2 > len(self._x):
            dim = 3 + 2 * 2 * ((len(self._x) - 3) // 2)  # double the landmark capacity
            x, P = np.zeros(dim), np.zeros((dim, dim))
            x[:n], P[:n, :n] = self._x[:n], self._P[:n, :n]
            self._x, self._P = x, P
        self._x[n : n + 2] = 0.0
        self._P[n : n + 2, : n + 2] = 0.0
        self._P[: n + 2, n : n + 2] = 0.0
        self._size = n + 2
        self._slot[landmark_id] = n
        self.landmark_ids.append(landmark_id)
        return n

    def remove_landmarks(self, landmark_ids) -> None:
        """Marginalize the landmarks ``landmark_ids`` out of the state: their rows and columns
        go, the others keep their order (a Gaussian's marginal is its sub-block)."""
        gone = set(landmark_ids)
        if not gone:
            return
        keep_ids = [j for j in self.landmark_ids if j not in gone]
        rows = np.r_[0:3, [self._slot[j] + a for j in keep_ids for a in (0, 1)]].astype(int)
        n = len(rows)
        self._x[:n] = self._x[rows]
        self._P[:n, :n] = self._P[np.ix_(rows, rows)]
        self._size = n
        self.landmark_ids = keep_ids
        self._slot = {j: 3 + 2 * i for i, j in enumerate(keep_ids)}
        self.heading_ids -= gone

    def add_symmetric(self, a: np.ndarray, b: np.ndarray) -> None:
        """``P <- P + a b^T + b a^T`` for ``a``, ``b`` ``(n,)``, in place like
        :meth:`subtract_outer` (a symmetric rank-2 change)."""
        self.add_outer(np.column_stack([a, b]), np.column_stack([b, a]))

    def subtract_outer(self, V: np.ndarray) -> None:
        """``P <- P - V V^T`` for ``V`` ``(n, k)``, keeping ``P`` exactly symmetric.

        Small states (``n <`` :data:`_IN_PLACE_FROM`): numpy's ``V @ V.T``, which BLAS computes
        as a symmetric rank-k product (one triangle, then copied), subtracted elementwise.
        Large states: no ``n x n`` temporary; the first ``n`` rows of the row-major buffer are,
        read column-major, a contiguous ``(capacity, n)`` matrix whose leading ``n x n`` block
        is ``P^T = P``, and ``dgemm`` updates it in place with ``V_padded V^T`` (padding rows
        zero).  BLAS does not promise that entries ``(i, j)`` and ``(j, i)`` round alike
        (OpenBLAS's Zen kernels differ by an ulp once ``k >= 8``), so the upper triangle is then
        copied onto the lower one (:func:`_mirror_upper`).
        """
        V = np.asarray(V, dtype=float)
        self.add_outer(V, V, -1.0)

    def add_outer(self, V: np.ndarray, W: np.ndarray, alpha: float = 1.0) -> None:
        """``P <- P + alpha V W^T`` for ``V``, ``W`` ``(n, k)`` whose product is symmetric, in
        one pass and keeping ``P`` exactly symmetric (the paths of :meth:`subtract_outer`)."""
        n = self._size
        if n < _IN_PLACE_FROM and W is V and alpha == -1.0:  # P - V V^T: one pass fewer
            self._P[:n, :n] -= V @ V.T
            return
        if n < _IN_PLACE_FROM:
            M = V @ W.T
            if W is not V:  # numpy's V @ V.T is exactly symmetric already
                M += M.T.copy()
                alpha *= 0.5
            M *= alpha
            self._P[:n, :n] += M
            return
        padded = np.zeros((self._P.shape[0], V.shape[1]))
        padded[:n] = V
        target = self._P[:n, :].T
        out = dgemm(alpha, padded, W, beta=1.0, c=target, trans_b=True, overwrite_c=True)
        if not np.shares_memory(out, self._P):  # pragma: no cover - BLAS wrapper copied
            self._P[:n, :] = out.T
        _mirror_upper(self._P, n)

    def copy(self) -> EKFState:
        """An independent state with the same landmarks, mean and covariance."""
        out = EKFState(self.mean[:3], self.cov[:3, :3], capacity=max(self.num_landmarks, 1))
        for lm in self.landmark_ids:
            out.append_landmark(lm)
        out.mean[:] = self.mean
        out.cov[:] = self.cov
        out.heading_ids = set(self.heading_ids)
        return out


#: State dimension from which the in-place ``dgemm`` (plus the mirror) beats numpy's symmetric
#: product and temporary: measured between 1000 and 2000 on the 2-core development machine
#: (benchmarks/ekf_scaling.py times both sides of it).
_IN_PLACE_FROM = 1500
_BLOCK = 64  # rows per strip: the diagonal tile and its strip stay in cache
_STRICT_LOWER: dict[int, np.ndarray] = {}


def _strict_lower(m: int) -> np.ndarray:
    """Boolean mask of the strict lower triangle of an ``m x m`` tile (cached)."""
    mask = _STRICT_LOWER.get(m)
    if mask is None:
        mask = _STRICT_LOWER[m] = np.tri(m, k=-1, dtype=bool)
    return mask


def _mirror_upper(P: np.ndarray, n: int) -> None:
    """Copy the strict upper triangle of ``P[:n, :n]`` onto the lower one, one strip of
    ``_BLOCK`` columns at a time (a masked copy of the diagonal tile, one transposed copy of
    the strip below it), so that reads and writes stay in cache."""
    for i in range(0, n, _BLOCK):
        e = min(i + _BLOCK, n)
        tile = P[i:e, i:e]
        np.copyto(tile, tile.T, where=_strict_lower(e - i))
        if e < n:
            P[e:n, i:e] = P[i:e, e:n].T
