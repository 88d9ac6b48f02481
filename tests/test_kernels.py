"""Kernels: numeric vs CasADi (values and Jacobians), against an independent reference."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import pikempc as pk
from conftest import rbf


@pytest.mark.parametrize("ell", [0.3, 1.7, [0.2, 1.0, 3.0]])
def test_gaussian_numeric_matches_reference(rng, ell):
    A = rng.normal(size=(7, 3))
    B = rng.normal(size=(5, 3))
    k = pk.GaussianKernel(ell)
    np.testing.assert_allclose(k(A, B), rbf(A, B, ell), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k(A), rbf(A, A, ell), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(k.gram(A), rbf(A, A, ell), rtol=1e-12, atol=1e-14)


def test_gaussian_docstring_value():
    # exp(-||(0,0)-(1,1)||^2 / (2*0.25)) = exp(-4)
    k = pk.GaussianKernel(0.5)
    assert k(np.zeros((1, 2)), np.ones((1, 2)))[0, 0] == pytest.approx(np.exp(-4.0), rel=1e-14)


def test_per_dimension_length_scale_equals_rescaling(rng):
    ell = np.array([0.1, 2.0])
    A, B = rng.normal(size=(6, 2)), rng.normal(size=(4, 2))
    per_dim = pk.GaussianKernel(ell)(A, B)
    unit = pk.GaussianKernel(1.0)(A / ell, B / ell)
    np.testing.assert_allclose(per_dim, unit, rtol=1e-12)
    # a per-dimension length scale is not the same as any scalar one here
    assert not np.allclose(per_dim, pk.GaussianKernel(0.1)(A, B))


def test_gram_far_offset_accuracy():
    # Points far from the origin but close to each other: the expanded-norm formula must not
    # lose the small distances (catastrophic cancellation).
    base = np.full((1, 2), 50.0)
    A = base + np.array([[0.0, 0.0], [0.01, 0.0], [0.0, 0.02]])
    k = pk.GaussianKernel(0.01)
    np.testing.assert_allclose(k(A), rbf(A, A, 0.01), rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("ell", [0.7, [0.5, 1.5, 0.9]])
def test_symbolic_matches_numeric_and_jacobian(rng, ell):
    centres = rng.normal(size=(6, 3))
    z0 = rng.normal(size=3)
    k = pk.GaussianKernel(ell)
    z = ca.SX.sym("z", 3)
    col = k.symbolic(centres, z)
    assert col.shape == (6, 1)
    f = ca.Function("k", [z], [col, ca.jacobian(col, z)])
    val, jac = (np.asarray(v) for v in f(z0))
    np.testing.assert_allclose(val.ravel(), rbf(centres, z0[None], ell).ravel(), rtol=1e-12)
    # closed form: d/dz exp(-|(c-z)/l|^2/2) = k * (c - z) / l^2
    ell2 = np.broadcast_to(np.asarray(ell, float), (3,)) ** 2
    expected = rbf(centres, z0[None], ell) * (centres - z0) / ell2
    np.testing.assert_allclose(jac, expected, rtol=1e-10, atol=1e-14)
    # and finite differences of the numeric kernel
    h = 1e-6
    fd = np.column_stack(
        [(k(centres, (z0 + h * e)[None]) - k(centres, (z0 - h * e)[None]))[:, 0] / (2 * h) for e in np.eye(3)]
    )
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-8)


def test_symbolic_rejects_wrong_shape():
    k = pk.GaussianKernel(1.0)
    with pytest.raises(ValueError, match=r"z: expected a CasADi column of shape \(2, 1\)"):
        k.symbolic(np.zeros((3, 2)), ca.SX.sym("z", 3))


def test_product_kernel_numeric_symbolic_and_jacobian(rng):
    kx, ku = pk.GaussianKernel([0.4, 0.8]), pk.GaussianKernel(1.3)
    pkern = pk.ProductKernel(kx, ku, split=2)
    Z = rng.normal(size=(8, 3))
    Zb = rng.normal(size=(4, 3))
    ref = rbf(Z[:, :2], Zb[:, :2], [0.4, 0.8]) * rbf(Z[:, 2:], Zb[:, 2:], 1.3)
    np.testing.assert_allclose(pkern(Z, Zb), ref, rtol=1e-12)
    np.testing.assert_allclose(pkern(Z), rbf(Z[:, :2], Z[:, :2], [0.4, 0.8]) * rbf(Z[:, 2:], Z[:, 2:], 1.3), rtol=1e-12)
    z = ca.SX.sym("z", 3)
    col = pkern.symbolic(Z, z)
    f = ca.Function("k", [z], [col, ca.jacobian(col, z)])
    z0 = Zb[0]
    val, jac = (np.asarray(v) for v in f(z0))
    np.testing.assert_allclose(val.ravel(), ref[:, 0], rtol=1e-12)
    h = 1e-6
    fd = np.column_stack([(pkern(Z, (z0 + h * e)[None]) - pkern(Z, (z0 - h * e)[None]))[:, 0] / (2 * h) for e in np.eye(3)])
    np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-8)


def test_product_kernel_bad_arguments():
    with pytest.raises(TypeError, match="expected Kernel instances"):
        pk.ProductKernel(pk.GaussianKernel(), "rbf", split=1)
    with pytest.raises(ValueError, match="split: expected a positive integer"):
        pk.ProductKernel(pk.GaussianKernel(), pk.GaussianKernel(), split=0)


@settings(max_examples=25, deadline=None)
@given(
    A=arrays(np.float64, st.tuples(st.integers(1, 12), st.integers(1, 4)), elements=st.floats(-5, 5)),
    ell=st.floats(0.05, 10.0),
)
def test_gram_symmetric_psd(A, ell):
    G = pk.GaussianKernel(ell).gram(A)
    assert G.shape == (A.shape[0], A.shape[0])
    np.testing.assert_allclose(G, G.T, atol=1e-12)
    np.testing.assert_allclose(np.diag(G), 1.0, atol=1e-12)
    assert np.all(G >= 0) and np.all(G <= 1 + 1e-12)
    eig = np.linalg.eigvalsh(0.5 * (G + G.T))
    assert eig.min() >= -1e-9 * A.shape[0]
    np.testing.assert_allclose(G, rbf(A, A, ell), atol=1e-10)


@settings(max_examples=20, deadline=None)
@given(
    Z=arrays(np.float64, st.tuples(st.integers(1, 10), st.just(3)), elements=st.floats(-3, 3)),
    lx=st.floats(0.1, 5.0),
    lu=st.floats(0.1, 5.0),
)
def test_product_gram_symmetric_psd(Z, lx, lu):
    G = pk.ProductKernel(pk.GaussianKernel(lx), pk.GaussianKernel(lu), split=1).gram(Z)
    np.testing.assert_allclose(G, G.T, atol=1e-12)
    assert np.linalg.eigvalsh(0.5 * (G + G.T)).min() >= -1e-9 * Z.shape[0]


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, [1.0, 0.0]])
def test_nonpositive_length_scale_rejected(bad):
    with pytest.raises(pk.ValidationError, match="length_scale: expected positive finite values"):
        pk.GaussianKernel(bad)


def test_length_scale_dimension_mismatch():
    with pytest.raises(ValueError, match=r"length_scale: expected 2 entries \(one per dimension\), got 3"):
        pk.GaussianKernel([1.0, 1.0, 1.0])(np.zeros((2, 2)))
