"""Triangular solves with a lower factor kept row-major in a larger buffer, at memory speed.

A factor that grows in place lives in the top-left block of a (capacity, capacity) row-major
array, a view that is not contiguous. scipy's BLAS wrappers take no leading dimension, so they
would copy that block (O(M^2) memory traffic, more than the solve itself). This module calls
BLAS ``dtrsv`` / ``dtrsm`` from :mod:`scipy.linalg.cython_blas` (the BLAS scipy links, no new
dependency) through :mod:`ctypes`, with the buffer's row length as the leading dimension: the
row-major lower ``L`` is the column-major upper ``L^T``. One solve reads the triangle once.
"""

from __future__ import annotations

import ctypes
from functools import cache

import numpy as np
from scipy.linalg import cython_blas

__all__ = ["solve_lower_rows"]

_int, _double = ctypes.c_int, ctypes.c_double
_ptr = ctypes.c_void_p


@cache
def _blas(name: str, *argtypes: type) -> ctypes._CFuncPtr:
    capsule = cython_blas.__pyx_capi__[name]
    get_name, get_pointer = ctypes.pythonapi.PyCapsule_GetName, ctypes.pythonapi.PyCapsule_GetPointer
    get_name.restype, get_name.argtypes = ctypes.c_char_p, [ctypes.py_object]
    get_pointer.restype, get_pointer.argtypes = ctypes.c_void_p, [ctypes.py_object, ctypes.c_char_p]
    return ctypes.CFUNCTYPE(None, *argtypes)(get_pointer(capsule, get_name(capsule)))


def _dtrsv() -> ctypes._CFuncPtr:  # uplo, trans, diag, n, a, lda, x, incx
    return _blas("dtrsv", ctypes.c_char_p, ctypes.c_char_p, ctypes.c_char_p, _ptr, _ptr, _ptr, _ptr, _ptr)


def _dtrsm() -> ctypes._CFuncPtr:  # side, uplo, transa, diag, m, n, alpha, a, lda, b, ldb
    char = ctypes.c_char_p
    return _blas("dtrsm", char, char, char, char, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr, _ptr)


def solve_lower_rows(buffer: np.ndarray, size: int, rhs: np.ndarray, *, transpose: bool = False) -> np.ndarray:
    """Solve ``L x = rhs`` (or ``L^T x = rhs``) in place, ``L = tril(buffer[:size, :size])``.

    ``buffer`` is a C-contiguous float64 (capacity, >= size) array (its upper triangle is never
    read); ``rhs`` a C-contiguous float64 array of shape (size,) or (size, k), overwritten with
    ``x`` and returned.
    """
    if buffer.dtype != np.float64 or not buffer.flags.c_contiguous or buffer.shape[0] < size or buffer.shape[1] < size:
        raise ValueError(f"expected a C-contiguous float64 buffer of at least ({size}, {size}), got {buffer.dtype} {buffer.shape}")
    if rhs.dtype != np.float64 or not rhs.flags.c_contiguous or not rhs.flags.writeable or rhs.shape[0] != size or rhs.ndim > 2:
        raise ValueError(f"expected a writeable C-contiguous float64 right-hand side with {size} rows, got {rhs.dtype} {rhs.shape}")
    if size == 0 or rhs.size == 0:
        return rhs
    n, lda = _int(size), _int(buffer.shape[1])
    ref = ctypes.byref
    if rhs.ndim == 1 or rhs.shape[1] == 1:
        # column-major U = L^T: L x = b is U^T x = b ("T"), L^T x = b is U x = b ("N")
        _dtrsv()(b"U", b"N" if transpose else b"T", b"N", ref(n), _ptr(buffer.ctypes.data), ref(lda), _ptr(rhs.ctypes.data), ref(_int(1)))
        return rhs
    # rhs row-major (size, k) is column-major X^T (k, size): L X = B is X^T U = B^T, L^T X = B is X^T U^T = B^T
    k, one = _int(rhs.shape[1]), _double(1.0)
    _dtrsm()(b"R", b"U", b"T" if transpose else b"N", b"N", ref(k), ref(n), ref(one), _ptr(buffer.ctypes.data), ref(lda), _ptr(rhs.ctypes.data), ref(k))
    return rhs
