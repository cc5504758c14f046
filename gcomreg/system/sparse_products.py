"""Sparse-times-dense products that add into a given array (pure numpy/scipy).

``A @ X`` with a ``scipy.sparse`` matrix allocates a new result, and ``A.T @ X`` of a CSR
matrix allocates, zeroes and returns a result the size of ``A``'s column space: for the
projector's back projection that is a fresh 8 MB image per view at 128³, added into the
accumulator and thrown away. These helpers call scipy's own compiled loops
(``scipy.sparse._sparsetools``: ``csr_matvecs`` / ``csc_matvecs``, the ones ``A @ X`` runs,
which release the GIL) on a row range of a CSR matrix, adding into ``out`` in place; the
transpose is read from the CSR arrays as a CSC matrix, so no transposed copy is stored.
``A @ X`` for one row range is then exactly what scipy computes (same loop, same order);
where the private module is missing (a future scipy), the same products are made with the
public API and added (same values up to the order of the additions).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

__all__ = ["CsrArrays", "add_product", "add_transposed_product"]

try:  # scipy's compiled loops behind A @ X; private, hence the fallback below
    from scipy.sparse import _sparsetools as _st

    _CSR_MATVECS: Any = getattr(_st, "csr_matvecs", None)
    _CSC_MATVECS: Any = getattr(_st, "csc_matvecs", None)
    _CSR_MATVEC: Any = getattr(_st, "csr_matvec", None)
    _CSC_MATVEC: Any = getattr(_st, "csc_matvec", None)
except ImportError:  # pragma: no cover - depends on the scipy build
    _CSR_MATVECS = _CSC_MATVECS = _CSR_MATVEC = _CSC_MATVEC = None


class CsrArrays:
    """A CSR matrix as its three arrays (``indptr``, ``indices``: one integer dtype; ``data``
    float32), with its shape. Row ranges are taken without copying."""

    __slots__ = ("data", "indices", "indptr", "shape")

    def __init__(self, matrix: sp.csr_matrix | sp.csr_array) -> None:
        m = sp.csr_matrix(matrix)
        m.sum_duplicates()
        index = np.int32 if m.nnz < 2**31 - 1 and max(m.shape) < 2**31 - 1 else np.int64
        self.indptr: NDArray[np.integer] = np.ascontiguousarray(m.indptr, dtype=index)
        self.indices: NDArray[np.integer] = np.ascontiguousarray(m.indices, dtype=index)
        self.data: NDArray[np.float32] = np.ascontiguousarray(m.data, dtype=np.float32)
        self.shape = (int(m.shape[0]), int(m.shape[1]))

    @property
    def nbytes(self) -> int:
        return int(self.indptr.nbytes + self.indices.nbytes + self.data.nbytes)

    @property
    def nnz(self) -> int:
        return int(self.data.size)

    def rows(self, r0: int, r1: int) -> sp.csr_matrix:
        """Rows ``r0 ≤ r < r1`` as a scipy CSR matrix (for the public-API path and for tests)."""
        ptr = self.indptr[r0 : r1 + 1]
        a, b = int(ptr[0]), int(ptr[-1])
        return sp.csr_matrix(
            (self.data[a:b], self.indices[a:b], ptr - ptr[0]), shape=(r1 - r0, self.shape[1]), copy=False
        )


def _check_out(out: NDArray[np.float32], shape: tuple[int, ...]) -> None:
    if out.dtype != np.float32 or not out.flags.c_contiguous or not out.flags.writeable or out.shape != shape:
        raise ValueError(f"out must be a writeable C-contiguous float32 array of shape {shape}")


def add_product(a: CsrArrays, x: NDArray[np.float32], out: NDArray[np.float32], *, rows: tuple[int, int]) -> None:
    """``out += A[r0:r1] @ x`` for ``rows = (r0, r1)``; ``x`` is ``(n_cols,)`` or ``(n_cols, k)``
    float32, ``out`` C-contiguous float32 of shape ``(r1 − r0,)`` or ``(r1 − r0, k)``."""
    r0, r1 = rows
    n_vecs = 1 if x.ndim == 1 else int(x.shape[1])
    _check_out(out, (r1 - r0,) if x.ndim == 1 else (r1 - r0, n_vecs))
    if x.shape[0] != a.shape[1]:
        raise ValueError(f"x has {x.shape[0]} rows, the matrix {a.shape[1]} columns")
    xs = np.ascontiguousarray(x, dtype=np.float32).ravel()
    kernel = _CSR_MATVEC if x.ndim == 1 else _CSR_MATVECS
    if kernel is None:  # without scipy's private loops
        out += a.rows(r0, r1) @ x
        return
    ptr = a.indptr[r0 : r1 + 1]
    if x.ndim == 1:
        kernel(r1 - r0, a.shape[1], ptr, a.indices, a.data, xs, out.ravel())
    else:
        kernel(r1 - r0, a.shape[1], n_vecs, ptr, a.indices, a.data, xs, out.ravel())


def add_transposed_product(
    a: CsrArrays, y: NDArray[np.float32], out: NDArray[np.float32], *, rows: tuple[int, int]
) -> None:
    """``out += A[r0:r1]ᵀ @ y`` for ``rows = (r0, r1)``: ``y`` is ``(r1 − r0,)`` or
    ``(r1 − r0, k)`` float32, ``out`` C-contiguous float32 of shape ``(n_cols,)`` or
    ``(n_cols, k)``. The CSR rows are read as the columns of a CSC matrix (no transposed copy)."""
    r0, r1 = rows
    n_vecs = 1 if y.ndim == 1 else int(y.shape[1])
    _check_out(out, (a.shape[1],) if y.ndim == 1 else (a.shape[1], n_vecs))
    if y.shape[0] != r1 - r0:
        raise ValueError(f"y has {y.shape[0]} rows for {r1 - r0} matrix rows")
    ys = np.ascontiguousarray(y, dtype=np.float32).ravel()
    kernel = _CSC_MATVEC if y.ndim == 1 else _CSC_MATVECS
    if kernel is None:  # without scipy's private loops
        out += a.rows(r0, r1).T @ y
        return
    ptr = a.indptr[r0 : r1 + 1]
    if y.ndim == 1:
        kernel(a.shape[1], r1 - r0, ptr, a.indices, a.data, ys, out.ravel())
    else:
        kernel(a.shape[1], r1 - r0, n_vecs, ptr, a.indices, a.data, ys, out.ravel())
