"""Sparse products that add into an array: the values scipy's own products give."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

import gcomreg.system.sparse_products as spp
from gcomreg.system.sparse_products import CsrArrays, add_product, add_transposed_product


@pytest.fixture(params=["compiled", "public"])
def kernels(request, monkeypatch):
    """Both paths: scipy's compiled loops, and the public-API fallback used without them."""
    if request.param == "public":
        for name in ("_CSR_MATVECS", "_CSC_MATVECS", "_CSR_MATVEC", "_CSC_MATVEC"):
            monkeypatch.setattr(spp, name, None)
    return request.param


def _matrix(seed=0):
    return sp.random(40, 30, density=0.15, format="csr", dtype=np.float32, random_state=seed)


@pytest.mark.parametrize("k", [None, 5])
def test_row_ranges_add_the_products_in_place(kernels, k):
    a = _matrix()
    m = CsrArrays(a)
    rng = np.random.default_rng(1)
    x = rng.random((30,) if k is None else (30, k)).astype(np.float32)
    base = rng.random((12,) if k is None else (12, k)).astype(np.float32)
    out = base.copy()
    add_product(m, x, out, rows=(7, 19))
    assert np.allclose(out, base + a[7:19] @ x, rtol=1e-6, atol=0)
    fresh = np.zeros_like(base)
    add_product(m, x, fresh, rows=(7, 19))
    assert np.array_equal(fresh, a[7:19] @ x)  # into zeros: exactly scipy's product
    y = rng.random((12,) if k is None else (12, k)).astype(np.float32)
    acc = rng.random((30,) if k is None else (30, k)).astype(np.float32)
    want = acc + a[7:19].T @ y
    add_transposed_product(m, y, acc, rows=(7, 19))
    assert np.allclose(acc, want, rtol=1e-6, atol=1e-7)


def test_the_whole_transpose_is_scipys_transposed_product():
    a = _matrix(2)
    m = CsrArrays(a)
    y = np.random.default_rng(3).random(40).astype(np.float32)
    out = np.zeros(30, np.float32)
    add_transposed_product(m, y, out, rows=(0, 40))
    assert np.array_equal(out, sp.csr_matrix(a.T) @ y)


def test_an_output_that_cannot_be_written_in_place_is_refused():
    m = CsrArrays(_matrix())
    x = np.ones((30, 4), np.float32)
    with pytest.raises(ValueError, match="C-contiguous"):
        add_product(m, x, np.zeros((4, 10), np.float32).T, rows=(0, 10))
    with pytest.raises(ValueError, match="float32"):
        add_product(m, x, np.zeros((10, 4), np.float64), rows=(0, 10))
    with pytest.raises(ValueError, match="columns"):
        add_product(m, np.ones((29, 4), np.float32), np.zeros((10, 4), np.float32), rows=(0, 10))
