"""BLAS's symmetric rank-k updates of one triangle of the EKF's covariance buffer, in place.

The state keeps ``P`` in the leading ``n x n`` block of a row-major ``(capacity, capacity)``
buffer (:class:`~dbnslam.ekf.state.EKFState`).  Read column-major with leading dimension
``capacity``, that block is ``P^T = P``, and its *upper* triangle (row-major) is the *lower*
triangle (column-major) that ``dsyrk`` / ``dsyr2k`` update: ``n^2 k`` flops and one pass over
half the matrix, the floor of a symmetric rank-k update.  scipy's f2py wrappers take no leading
dimension (they would copy the block), so the Fortran routines are called through
``scipy.linalg.cython_blas``'s function pointers (the same BLAS numpy's and scipy's calls use).
"""

from __future__ import annotations

import ctypes
import functools

import numpy as np
from scipy.linalg import cython_blas

__all__ = ["upper_rank_k", "upper_rank_2k"]

_INT, _DOUBLE = ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_double)


@functools.cache
def _routine(name: str, arguments: tuple):
    """The Fortran routine ``name`` of scipy's BLAS as a ctypes function."""
    capsule = cython_blas.__pyx_capi__[name]
    api = ctypes.pythonapi
    api.PyCapsule_GetName.restype, api.PyCapsule_GetName.argtypes = (
        ctypes.c_char_p,
        [ctypes.py_object],
    )
    api.PyCapsule_GetPointer.restype = ctypes.c_void_p
    api.PyCapsule_GetPointer.argtypes = [ctypes.py_object, ctypes.c_char_p]
    pointer = api.PyCapsule_GetPointer(capsule, api.PyCapsule_GetName(capsule))
    return ctypes.CFUNCTYPE(None, *arguments)(pointer)


_SYRK = ("dsyrk", (ctypes.c_char_p, ctypes.c_char_p, _INT, _INT, _DOUBLE, ctypes.c_void_p,
                   _INT, _DOUBLE, ctypes.c_void_p, _INT))  # fmt: skip
_SYR2K = ("dsyr2k", (ctypes.c_char_p, ctypes.c_char_p, _INT, _INT, _DOUBLE, ctypes.c_void_p,
                     _INT, ctypes.c_void_p, _INT, _DOUBLE, ctypes.c_void_p, _INT))  # fmt: skip


def _int(value: int):
    """A Fortran ``INTEGER`` argument (by reference)."""
    return ctypes.byref(ctypes.c_int(value))


def _double(value: float):
    """A Fortran ``DOUBLE PRECISION`` argument (by reference)."""
    return ctypes.byref(ctypes.c_double(value))


def _check(buffer: np.ndarray, n: int, *factors: np.ndarray) -> list[np.ndarray]:
    if buffer.dtype != np.float64 or not buffer.flags.c_contiguous or buffer.ndim != 2:
        raise ValueError("the covariance buffer must be a C-ordered float64 matrix")
    if not 0 <= n <= min(buffer.shape):
        raise ValueError(f"state size {n} outside the buffer {buffer.shape}")
    out = [np.asfortranarray(f[:n], dtype=np.float64) for f in factors]
    if any(f.ndim != 2 or f.shape != out[0].shape for f in out):
        raise ValueError("the factors must be (n, k) matrices of one shape")
    return out


def upper_rank_k(buffer: np.ndarray, n: int, V: np.ndarray, alpha: float) -> None:
    """``P <- P + alpha V V^T`` on the upper triangle (row-major) of ``buffer[:n, :n]``, in
    place; ``V`` ``(n, k)``.  The lower triangle is not touched."""
    (A,) = _check(buffer, n, V)
    k = A.shape[1]
    if n == 0 or k == 0:
        return
    _routine(*_SYRK)(
        b"L", b"N", _int(n), _int(k), _double(alpha), A.ctypes.data, _int(n), _double(1.0),
        buffer.ctypes.data, _int(buffer.shape[1]),
    )  # fmt: skip


def upper_rank_2k(buffer: np.ndarray, n: int, V: np.ndarray, W: np.ndarray, alpha: float) -> None:
    """``P <- P + alpha (V W^T + W V^T)`` on the upper triangle (row-major) of
    ``buffer[:n, :n]``, in place; ``V``, ``W`` ``(n, k)``.  The lower triangle is not
    touched."""
    A, B = _check(buffer, n, V, W)
    k = A.shape[1]
    if n == 0 or k == 0:
        return
    _routine(*_SYR2K)(
        b"L", b"N", _int(n), _int(k), _double(alpha), A.ctypes.data, _int(n), B.ctypes.data,
        _int(n), _double(1.0), buffer.ctypes.data, _int(buffer.shape[1]),
    )  # fmt: skip
