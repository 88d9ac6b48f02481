"""Kernels: numeric vs CasADi (values and Jacobians), against an independent reference."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import pikempc as pk
from conftest import rbf
from pikempc.blocks import Hyperparameter, check_kernel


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


# ---------------------------------------------------------------------------------------------
# Test-only kernels (not Gaussian): the contract checks and the product's non-fused path.


class LaplacianL1Kernel(pk.Kernel):
    """``exp(-|a - b|_1 / ell)``: a product of 1-D Laplacian (Matern-1/2) kernels, hence PSD."""

    def __init__(self, length_scale=1.0):
        if not float(length_scale) > 0:
            raise pk.ValidationError(f"length_scale: expected a positive number, got {length_scale!r}")
        self.length_scale = float(length_scale)

    def __repr__(self):
        return f"LaplacianL1Kernel({self.length_scale})"

    @property
    def hyperparameters(self):
        return (Hyperparameter("length_scale", self.length_scale, (1e-5, 1e5)),)

    def evaluate(self, a, b=None):
        b = a if b is None else b
        return np.exp(-np.abs(a[:, None, :] - b[None, :, :]).sum(axis=2) / self.length_scale)

    def symbolic(self, centres, z):
        centres = np.atleast_2d(np.asarray(centres, float))
        diff = ca.DM(np.ascontiguousarray(centres.T)) - ca.repmat(z, 1, centres.shape[0])
        return ca.exp(-ca.sum1(ca.fabs(diff)) / self.length_scale).T


class OnesKernel(pk.Kernel):
    """``k = 1``: PSD (rank one), no hyperparameters, the default ``evaluate_diag``."""

    def __repr__(self):
        return "OnesKernel()"

    def evaluate(self, a, b=None):
        return np.ones((a.shape[0], (a if b is None else b).shape[0]))

    def symbolic(self, centres, z):
        return ca.DM.ones(np.atleast_2d(centres).shape[0], 1) + 0 * z[0]


def laplacian_l1(A, B, ell):
    return np.exp(-np.abs(np.asarray(A)[:, None, :] - np.asarray(B)[None, :, :]).sum(axis=2) / ell)


G, P = pk.GaussianKernel, pk.ProductKernel

KERNEL_CONFIGURATIONS = {
    "gaussian scalar": (G(0.7), 3),
    "gaussian per-dimension": (G([0.4, 1.0, 2.5]), 3),
    "product of gaussians, scalar": (P(G(0.5), G(1.3), split=2), 3),
    "product of gaussians, per-dimension": (P(G([0.4, 0.8]), G([1.3, 0.6]), split=2), 4),
    "product gaussian x laplacian": (P(G([0.5, 0.9]), LaplacianL1Kernel(1.2), split=2), 3),
    "product laplacian x gaussian": (P(LaplacianL1Kernel(0.8), G(0.6), split=1), 3),
    "laplacian alone": (LaplacianL1Kernel(0.9), 2),
    "ones alone": (OnesKernel(), 2),
    "product ones x gaussian": (P(OnesKernel(), G(0.8), split=1), 3),
    "nested product of gaussians": (P(P(G(0.4), G([1.0, 2.0]), split=1), G(0.9), split=3), 5),
    "nested product with a laplacian": (P(G(0.7), P(LaplacianL1Kernel(1.1), G([0.5, 1.5]), split=1), split=2), 5),
}


@pytest.mark.parametrize("name", list(KERNEL_CONFIGURATIONS))
def test_check_kernel_on_every_configuration(name):
    kernel, n_dim = KERNEL_CONFIGURATIONS[name]
    check_kernel(kernel, n_dim)
    check_kernel(kernel, n_dim, rng=np.random.default_rng(7))


# ---------------------------------------------------------------------------------------------
# 1. Declared hyperparameters, get_params / set_params


def test_gaussian_declares_length_scale():
    (h,) = G(0.7).hyperparameters
    assert h == Hyperparameter("length_scale", np.array(0.7), (1e-5, 1e5))
    assert h.value.shape == () and not h.value.flags.writeable
    (h,) = G([0.5, 2.0]).hyperparameters
    np.testing.assert_array_equal(h.value, [0.5, 2.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        h.name = "sigma"


def test_with_hyperparameters_returns_a_new_kernel(rng):
    k = G(0.7)
    A = rng.normal(size=(5, 2))
    k2 = k.with_hyperparameters(length_scale=[0.3, 2.0])
    assert k2 is not k and isinstance(k2, G)
    assert float(k.length_scale) == 0.7  # unchanged
    np.testing.assert_allclose(k2(A), rbf(A, A, [0.3, 2.0]), rtol=1e-12)
    assert k.with_hyperparameters() is not k


def test_with_hyperparameters_rejects_unknown_names_and_bad_values():
    with pytest.raises(
        TypeError,
        match=r"^with_hyperparameters\(\) got unexpected keyword argument\(s\): ell, sigma; the kernel has hyperparameters \['length_scale'\]$",
    ):
        G(1.0).with_hyperparameters(sigma=1.0, ell=2.0)
    with pytest.raises(pk.ValidationError, match="length_scale: expected positive finite values"):
        G(1.0).with_hyperparameters(length_scale=-1.0)
    with pytest.raises(pk.ValidationError, match="length_scale: expected a scalar or a 1-D array"):
        G(1.0).with_hyperparameters(length_scale=np.ones((2, 2)))


def test_product_hyperparameters_are_prefixed(rng):
    k = P(G([0.4, 0.8]), G(1.3), split=2)
    assert [h.name for h in k.hyperparameters] == ["first__length_scale", "second__length_scale"]
    np.testing.assert_array_equal(k.hyperparameters[0].value, [0.4, 0.8])
    assert k.hyperparameters[1].bounds == (1e-5, 1e5)
    Z = rng.normal(size=(6, 3))
    k2 = k.with_hyperparameters(second__length_scale=0.2)
    assert k2.first is k.first and float(k2.second.length_scale) == 0.2 and k2.split == 2
    np.testing.assert_allclose(k2(Z), rbf(Z[:, :2], Z[:, :2], [0.4, 0.8]) * rbf(Z[:, 2:], Z[:, 2:], 0.2), rtol=1e-12)


def test_product_accepts_the_shared_length_scale(rng):
    Z = rng.normal(size=(6, 3))
    k = P(G([0.4, 0.8]), G(1.3), split=2).with_hyperparameters(length_scale=0.5)
    assert [float(h.value) for h in k.hyperparameters] == [0.5, 0.5]
    np.testing.assert_allclose(k(Z), rbf(Z, Z, 0.5), rtol=1e-12)
    # a prefixed name takes precedence over the shared one for its factor
    k = P(G(1.0), G(1.0), split=2).with_hyperparameters(length_scale=0.5, first__length_scale=2.0)
    assert [float(h.value) for h in k.hyperparameters] == [2.0, 0.5]
    # only the factors declaring the name get it
    k = P(OnesKernel(), G(1.0), split=1).with_hyperparameters(length_scale=0.5)
    assert isinstance(k.first, OnesKernel) and float(k.second.length_scale) == 0.5
    # the non-Gaussian factor's own length scale is set too
    k = P(LaplacianL1Kernel(1.0), G(1.0), split=1).with_hyperparameters(length_scale=0.5)
    assert k.first.length_scale == 0.5 and float(k.second.length_scale) == 0.5


def test_nested_product_hyperparameters():
    k = P(P(G(0.4), G([1.0, 2.0]), split=1), G(0.9), split=3)
    assert [h.name for h in k.hyperparameters] == ["first__first__length_scale", "first__second__length_scale", "second__length_scale"]
    assert k.shared_hyperparameter_names() == ["length_scale"]
    k2 = k.with_hyperparameters(length_scale=3.0, first__second__length_scale=[7.0, 8.0])
    assert [np.asarray(h.value).tolist() for h in k2.hyperparameters] == [3.0, [7.0, 8.0], 3.0]
    # a prefixed shared name sets every factor of that nested product
    k3 = k.with_hyperparameters(first__length_scale=5.0)
    assert [np.asarray(h.value).tolist() for h in k3.hyperparameters] == [5.0, 5.0, 0.9]


def test_product_with_hyperparameters_errors():
    k = P(G(1.0), G(1.0), split=1)
    with pytest.raises(
        TypeError,
        match=(
            r"^with_hyperparameters\(\) got unexpected keyword argument\(s\): first__sigma; the kernel has hyperparameters "
            r"\['first__length_scale', 'second__length_scale'\] \(or the shared name\(s\) \['length_scale'\], "
            r"set on every factor declaring them\)$"
        ),
    ):
        k.with_hyperparameters(first__sigma=1.0)
    with pytest.raises(TypeError, match=r"got unexpected keyword argument\(s\): length_scale; the kernel has hyperparameters \[\]$"):
        P(OnesKernel(), OnesKernel(), split=1).with_hyperparameters(length_scale=1.0)
    with pytest.raises(pk.ValidationError, match="length_scale: expected positive finite values"):
        k.with_hyperparameters(second__length_scale=0.0)
    with pytest.raises(pk.ValidationError, match="length_scale: expected positive finite values"):
        k.with_hyperparameters(length_scale=np.nan)


def test_get_params_are_the_constructor_arguments(rng):
    g = G([0.5, 2.0])
    assert set(g.get_params()) == {"length_scale"}
    k = P(g, G(1.3), split=2)
    params = k.get_params()
    assert set(params) == {"first", "second", "split"} and params["first"] is g and params["split"] == 2
    Z = rng.normal(size=(5, 3))
    np.testing.assert_array_equal(type(k)(**params)(Z), k(Z))
    np.testing.assert_array_equal(type(g)(**g.get_params())(Z[:, :2]), g(Z[:, :2]))


def test_set_params_validates_first_and_returns_self(rng):
    g = G(1.0)
    assert g.set_params(length_scale=0.5) is g and float(g.length_scale) == 0.5
    with pytest.raises(pk.ValidationError, match="length_scale: expected positive finite values"):
        g.set_params(length_scale=-2.0)
    assert float(g.length_scale) == 0.5  # unchanged by the failed call
    with pytest.raises(TypeError, match=r"^set_params\(\) got unexpected keyword argument\(s\): sigma; the kernel has parameters \['length_scale'\]$"):
        g.set_params(sigma=1.0)
    k = P(G(1.0), G(1.0), split=1)
    with pytest.raises(TypeError, match=r"set_params\(\) got unexpected keyword argument\(s\): first__length_scale; the kernel has parameters \['first', 'second', 'split'\]"):
        k.set_params(first__length_scale=1.0)
    with pytest.raises(ValueError, match="split: expected a positive integer"):
        k.set_params(split=0)
    assert k.split == 1


def test_the_fused_product_follows_changes_of_its_factors(rng):
    Z = rng.normal(size=(6, 2))
    g = G(1.0)
    k = P(g, G(1.0), split=1)
    np.testing.assert_allclose(k(Z), rbf(Z, Z, 1.0), rtol=1e-12)
    g.set_params(length_scale=0.3)  # the cached joint Gaussian must not go stale
    np.testing.assert_allclose(k(Z), rbf(Z[:, :1], Z[:, :1], 0.3) * rbf(Z[:, 1:], Z[:, 1:], 1.0), rtol=1e-12)
    k.set_params(second=G(0.2))
    np.testing.assert_allclose(k(Z), rbf(Z, Z, [0.3, 0.2]), rtol=1e-12)


def test_length_scale_is_a_read_only_copy():
    ell = np.array([0.5, 1.0])
    k = G(ell)
    ell[0] = 100.0
    assert k.length_scale.tolist() == [0.5, 1.0] and not k.length_scale.flags.writeable


# ---------------------------------------------------------------------------------------------
# 2. diag, 3. the product's factors


def test_diag_without_the_gram(rng):
    A = rng.normal(size=(7, 3))
    np.testing.assert_array_equal(G([0.2, 1.0, 3.0]).diag(A), np.ones(7))
    k = P(LaplacianL1Kernel(0.5), G(0.4), split=1)
    np.testing.assert_allclose(k.diag(A), np.diag(k(A)), rtol=1e-14)
    np.testing.assert_array_equal(OnesKernel().diag(A), np.ones(7))  # the generic default
    assert G(1.0).diag(np.zeros((0, 2))).shape == (0,)
    with pytest.raises(pk.NonFiniteError, match="a: expected finite values"):
        G(1.0).diag(np.array([[0.0, np.nan]]))
    with pytest.raises(ValueError, match=r"length_scale: expected 2 entries \(one per dimension\), got 3"):
        G([1.0, 1.0, 1.0]).diag(np.zeros((2, 2)))


def test_product_factors(rng):
    k = P(G([0.4, 0.8]), G(1.3), split=2)
    Z, Zb = rng.normal(size=(8, 3)), rng.normal(size=(4, 3))
    kx, ku = k.factors(Z, Zb)
    np.testing.assert_allclose(kx, rbf(Z[:, :2], Zb[:, :2], [0.4, 0.8]), rtol=1e-12)
    np.testing.assert_allclose(ku, rbf(Z[:, 2:], Zb[:, 2:], 1.3), rtol=1e-12)
    np.testing.assert_allclose(kx * ku, k(Z, Zb), rtol=1e-12)
    gx, gu = k.factors(Z)
    np.testing.assert_allclose(gx * gu, k(Z), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(gu, gu.T, atol=1e-15)
    assert isinstance(k.first, G) and isinstance(k.second, G) and k.split == 2


def test_product_needs_more_columns_than_split():
    k = P(G(1.0), G(1.0), split=2)
    for call in (lambda: k(np.zeros((3, 2))), lambda: k.diag(np.zeros((3, 2))), lambda: k.factors(np.zeros((3, 1)))):
        with pytest.raises(pk.ShapeError, match=r"split=2 expected more than 2 columns"):
            call()
    with pytest.raises(ValueError, match=r"z: expected a CasADi column of shape \(3, 1\)"):
        k.symbolic(np.zeros((4, 3)), ca.SX.sym("z", 2))


# ---------------------------------------------------------------------------------------------
# 4. The fused symbolic Gaussian


def difference_form(centres, z, ell):
    """The plain symbolic Gaussian: differences (c_i - z) / ell, squared and summed (d x n ops)."""
    ell = np.broadcast_to(np.asarray(ell, float), (centres.shape[1],))
    diff = (ca.DM(np.ascontiguousarray(centres.T)) - ca.repmat(z, 1, centres.shape[0])) / ca.repmat(ca.DM(ell), 1, centres.shape[0])
    return ca.exp(-0.5 * ca.sum1(diff**2)).T


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
@pytest.mark.parametrize("offset", [0.0, 1e3])
@pytest.mark.parametrize(
    "kernel, ell",
    [
        (G(0.7), 0.7),
        (G([0.3, 1.0, 2.0, 0.5, 1.5]), [0.3, 1.0, 2.0, 0.5, 1.5]),
        (P(G([0.4, 0.8, 1.1]), G(0.6), split=3), [0.4, 0.8, 1.1, 0.6, 0.6]),
        (P(P(G(0.9), G(0.5), split=2), G(1.7), split=4), [0.9, 0.9, 0.5, 0.5, 1.7]),
    ],
)
def test_fused_symbolic_equals_the_difference_form(rng, sym, offset, kernel, ell):
    centres = offset + rng.normal(size=(40, 5))
    z = sym.sym("z", 5)
    col = kernel.symbolic(centres, z)
    assert col.shape == (40, 1)
    fused = ca.Function("fused", [z], [col, ca.jacobian(col, z)])
    plain = ca.Function("plain", [z], [difference_form(centres, z, ell)])
    h = 1e-6
    for z0 in offset + rng.normal(size=(5, 5)):
        value, jac = (v.full() for v in fused(z0))
        np.testing.assert_allclose(value, plain(z0).full(), rtol=1e-12, atol=0)
        np.testing.assert_allclose(value[:, 0], rbf(centres, z0[None], ell)[:, 0], rtol=1e-12, atol=0)
        fd = np.column_stack([(kernel(centres, (z0 + h * e)[None]) - kernel(centres, (z0 - h * e)[None]))[:, 0] / (2 * h) for e in np.eye(5)])
        np.testing.assert_allclose(jac, fd, rtol=1e-5, atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(
    offset=st.floats(-1e3, 1e3),
    ell=st.floats(0.3, 5.0),
    seed=st.integers(0, 2**16),
)
def test_fused_symbolic_accurate_far_from_the_origin(offset, ell, seed):
    g = np.random.default_rng(seed)
    centres, z0 = offset + g.normal(size=(20, 3)), offset + g.normal(size=3)
    z = ca.SX.sym("z", 3)
    value = ca.Function("k", [z], [G(ell).symbolic(centres, z)])(z0).full()[:, 0]
    np.testing.assert_allclose(value, rbf(centres, z0[None], ell)[:, 0], rtol=1e-12, atol=0)


def _count(fun, op):
    return sum(fun.instruction_id(k) == op for k in range(fun.n_instructions()))


def test_fused_symbolic_is_cheaper_and_uses_one_exp_per_centre(rng):
    n, d = 500, 5
    centres, ell = rng.normal(size=(n, d)), np.array([0.5, 1.0, 1.5, 0.7, 2.0])
    z = ca.SX.sym("z", d)
    new = ca.Function("new", [z], [G(ell).symbolic(centres, z)])
    old = ca.Function("old", [z], [difference_form(centres, z, ell)])
    assert new.n_instructions() < 0.9 * old.n_instructions()
    product = ca.Function("p", [z], [P(G(ell[:3]), G(ell[3:]), split=3).symbolic(centres, z)])
    assert _count(product, ca.OP_EXP) == n and product.n_instructions() == new.n_instructions()
    mixed = ca.Function("m", [z], [P(G(ell[:3]), LaplacianL1Kernel(1.0), split=3).symbolic(centres, z)])
    assert _count(mixed, ca.OP_EXP) == 2 * n


def test_symbolic_with_no_centres():
    z = ca.SX.sym("z", 2)
    assert G(1.0).symbolic(np.zeros((0, 2)), z).shape == (0, 1)
    assert P(G(1.0), G(1.0), split=1).symbolic(np.zeros((0, 2)), z).shape == (0, 1)


# ---------------------------------------------------------------------------------------------
# 5. check_kernel finds broken kernels


class _AsymmetricKernel(G):
    def evaluate(self, a, b=None):
        out = super().evaluate(a, b)
        return out + 1e-6 * np.triu(out, 1) if b is None else out


class _WrongDiagKernel(G):
    def evaluate_diag(self, a):
        return 0.5 * np.ones(a.shape[0])


class _WrongSymbolicKernel(G):
    def symbolic(self, centres, z):
        return (1 + 1e-9) * super().symbolic(centres, z)


class _WrongJacobianKernel(G):
    def symbolic(self, centres, z):
        col = super().symbolic(centres, z)
        return ca.stop_diff(col, 1) if isinstance(z, ca.MX) else col  # right values, zero MX Jacobian


class _NotAKernelSquare(LaplacianL1Kernel):
    def evaluate(self, a, b=None):
        return -super().evaluate(a, b)  # symmetric, negative definite


class _BadParamsKernel(G):
    def __init__(self, sigma=1.0):
        super().__init__(sigma)


@pytest.mark.parametrize(
    "kernel, message",
    [
        (_AsymmetricKernel(1.0), r"the Gram is not symmetric: max \|G - G\^T\| = "),
        (_NotAKernelSquare(1.0), r"the Gram is not positive semi-definite: smallest eigenvalue"),
        (_WrongDiagKernel(1.0), r"diag\(a\) against the Gram's diagonal: differs by 0.5"),
        (_WrongSymbolicKernel(1.0), r"symbolic\(SX\) against the numeric kernel at z="),
        (_WrongJacobianKernel(1.0), r"the symbolic\(MX\) Jacobian against central finite differences at z="),
        (_BadParamsKernel(1.0), r"type\(kernel\)\(\*\*kernel.get_params\(\)\) failed: get_params: _BadParamsKernel does not store its constructor argument 'sigma'"),
    ],
)
def test_check_kernel_reports_failures(kernel, message):
    with pytest.raises(AssertionError, match=r"^check_kernel\(.*, n_dim=2\): " + message):
        check_kernel(kernel, 2)


def test_check_kernel_rejects_a_non_kernel():
    with pytest.raises(TypeError, match="kernel: expected a pikempc Kernel, got function"):
        check_kernel(lambda a, b: a @ b.T, 2)


def test_numeric_and_symbolic_kernels_agree_far_from_the_origin():
    k = pk.GaussianKernel(1e-3)
    a = np.array([[1e5, -3e4]])
    b = a + np.array([[1e-3, 0.5e-3]])
    exact = np.exp(-0.5 * (1.0 + 0.25))
    z = ca.SX.sym("z", 2)
    symbolic = float(ca.Function("k", [z], [k.symbolic(a, z)])(b.T))
    assert k(a, b)[0, 0] == pytest.approx(exact, rel=1e-6)
    assert symbolic == pytest.approx(exact, rel=1e-6)
    gram = k(np.vstack([a, b]))
    assert gram[0, 1] == pytest.approx(exact, rel=1e-6)


def test_direct_and_matrix_product_cross_grams_agree(monkeypatch):
    import pikempc.blocks.kernels as kernels

    k = pk.GaussianKernel([0.3, 0.7, 1.1])
    g = np.random.default_rng(2)
    a, b = g.uniform(-1, 1, (3, 3)), g.uniform(-1, 1, (50, 3))
    direct = k(a, b)  # small: explicit differences
    monkeypatch.setattr(kernels, "_DIRECT_LIMIT", 0)
    np.testing.assert_allclose(k(a, b), direct, rtol=1e-12, atol=1e-15)
    diff = (a[:, None, :] - b[None, :, :]) / np.array([0.3, 0.7, 1.1])
    np.testing.assert_allclose(direct, np.exp(-0.5 * np.sum(diff**2, axis=2)), rtol=1e-14)


def test_a_gaussian_subclass_is_not_fused_behind_its_back():
    class Scaled(pk.GaussianKernel):
        def evaluate(self, a, b=None):
            return 0.5 * super().evaluate(a, b)

    a = np.random.default_rng(0).normal(size=(4, 3))
    product = pk.ProductKernel(Scaled(1.0), pk.GaussianKernel(1.0), split=2)
    np.testing.assert_allclose(product(a), 0.5 * pk.GaussianKernel(1.0)(a), rtol=1e-12)
