"""The EKF-SLAM state of eq. (2.16): robot pose, then landmarks in order of first sighting.

``x = [x_r (3), m_1 (2), m_2 (2), ...]`` and its full covariance ``P``.  Storage is a buffer that
doubles when full, so adding a landmark copies the matrix only ``O(log n)`` times over a run;
``mean`` and ``cov`` are views of its leading ``n x n`` block.

A large state's rank-k updates change only the upper triangle (BLAS ``dsyrk``/``dsyr2k`` in
place, :mod:`.triangle_blas`); the lower one is then *stale* and is mirrored only when the full
matrix is read (:attr:`EKFState.cov`).  The step itself reads rows and the upper-aware
:meth:`EKFState.columns`, so a large map pays no mirror per step.
"""

from __future__ import annotations

import numpy as np

from .triangle_blas import upper_rank_2k, upper_rank_k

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
        self._stale_lower = False  # the lower triangle lags the upper (module docstring)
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
        """``(n, n)`` view of the state covariance (exactly symmetric: a lower triangle left
        stale by a large update is mirrored first)."""
        self.make_symmetric()
        return self._P[: self._size, : self._size]

    def make_symmetric(self) -> None:
        """Mirror the upper triangle onto a lower one left stale by a large update (nothing
        to do otherwise)."""
        if self._stale_lower:
            _mirror_upper(self._P, self._size)
            self._stale_lower = False

    @property
    def storage(self) -> np.ndarray:
        """``(n, n)`` view of the covariance as stored, without the mirror of :attr:`cov`:
        its upper triangle, its robot rows (and the ``3 x 3`` robot block) are always current;
        its lower triangle may be stale.  For the step's reads of those parts and its writes."""
        return self._P[: self._size, : self._size]

    def columns(self, cols) -> np.ndarray:
        """``P[:, cols]`` ``(n, c)``, a copy, read from the upper triangle where the lower is
        stale (the step's ``P grad h^T``, eq. 2.29, with no mirror)."""
        n = self._size
        if not self._stale_lower:
            return self._P[:n, cols]
        cols = np.asarray(cols).tolist()
        out = np.empty((n, len(cols)))
        t = 0
        while t < len(cols):  # a landmark's two columns are read together (one cache line)
            c = cols[t]
            w = 2 if t + 1 < len(cols) and cols[t + 1] == c + 1 else 1
            out[:c, t : t + w] = self._P[:c, c : c + w]  # above the diagonal: the columns
            out[c:, t : t + w] = self._P[c : c + w, c:n].T  # from it on: the rows (P symmetric)
            if w == 2:  # the entry below the diagonal of the pair's own block
                out[c, t + 1] = self._P[c, c + 1]
            t += w
        return out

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
        self.make_symmetric()  # the rows kept are read whole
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
        Large states: no ``n x n`` temporary and half the work: BLAS ``dsyrk`` updates the upper
        triangle in place (:mod:`.triangle_blas`); the lower one is mirrored only when the full
        matrix is read (:attr:`cov`; module docstring).
        """
        V = np.asarray(V, dtype=float)
        self.add_outer(V, V, -1.0)

    def add_outer(self, V: np.ndarray, W: np.ndarray, alpha: float = 1.0) -> None:
        """``P <- P + alpha V W^T`` for ``V``, ``W`` ``(n, k)`` whose product is symmetric, in
        one pass and keeping ``P`` exactly symmetric (the paths of :meth:`subtract_outer`)."""
        n = self._size
        if n < _IN_PLACE_FROM:
            P = self.cov  # the whole matrix is updated: mirrored first if it was stale
            if W is V and alpha == -1.0:  # P - V V^T: one pass fewer
                P -= V @ V.T
                return
            M = V @ W.T
            if W is not V:  # numpy's V @ V.T is exactly symmetric already
                M += M.T.copy()
                alpha *= 0.5
            M *= alpha
            P += M
            return
        if W is V:
            upper_rank_k(self._P, n, V, alpha)
        else:  # alpha V W^T, symmetric, is alpha / 2 (V W^T + W V^T)
            upper_rank_2k(self._P, n, V, W, 0.5 * alpha)
        self._stale_lower = True
        B = self._P[:3, :3]  # the robot block stays whole: the step reads it as stored
        B[1, 0], B[2, 0], B[2, 1] = B[0, 1], B[0, 2], B[1, 2]

    def copy(self) -> EKFState:
        """An independent state with the same landmarks, mean and covariance."""
        out = EKFState(self.mean[:3], self.cov[:3, :3], capacity=max(self.num_landmarks, 1))
        for lm in self.landmark_ids:
            out.append_landmark(lm)
        out.mean[:] = self.mean
        out.cov[:] = self.cov
        out.heading_ids = set(self.heading_ids)
        return out


#: State dimension from which the in-place ``dsyrk`` on one triangle is used instead of numpy's
#: symmetric product and temporary (benchmarks/ekf_scaling.py times both sides of it).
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
