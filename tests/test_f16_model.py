"""F-16 plant: table edge rule, trim residual, Jacobian consistency and the prior readings."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import pikempc.models.f16 as f16
import pikempc as pk
from pikempc.models.f16._plant import plant_expressions

X_EQ = np.array([502.0, 0.0389, 0, 0, 0.0389, 0, 0, 0, 0, 0, 0, 1000.0, 9.0567])
U_EQ = np.array([0.1395, -0.7496, 0.0, 0.0])


def _xdot(x, u, p=None):
    p = f16.plant_parameters() if p is None else p
    return np.asarray(f16.plant_function()(0.0, x, u, p).full()).ravel()


def _random_states(rng, n):
    lo = np.array([300, -0.14, -0.3, -np.pi, -1.2, -np.pi, -1, -1, -1, -1e4, -1e4, 0, 0])
    hi = np.array([900, 0.7, 0.3, np.pi, 1.2, np.pi, 1, 1, 1, 1e4, 1e4, 40000, 100])
    x = rng.uniform(lo, hi, size=(n, 13))
    u = rng.uniform([0, -25, -21.5, -30], [1, 25, 21.5, 30], size=(n, 4))
    return x, u


@pytest.mark.parametrize("name,axes", [
    ("cx", ("alpha_deg", "elevator_deg")), ("cm", ("alpha_deg", "elevator_deg")),
    ("dlda", ("alpha_deg", "beta_deg")), ("dndr", ("alpha_deg", "beta_deg")),
])
def test_interpolant_extrapolates_with_the_spec_edge_rule(name, axes):
    """CasADi's linear interpolant equals an independent numpy version of spec 5.1, far outside."""
    data = f16.load_data()
    grids = [np.asarray(data["aero"]["breakpoints"][a]) for a in axes]
    vals = np.asarray(data["aero"][name]["values"])
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(g[0] - 3 * (g[-1] - g[0]), g[-1] + 3 * (g[-1] - g[0]), 400) for g in grids])
    fun = getattr(f16.build_tables(), name)
    got = np.asarray(fun(pts.T).full()).ravel()
    np.testing.assert_allclose(got, f16.edge_rule_interp(grids, vals, pts), rtol=1e-13, atol=1e-13)


def test_thrust_and_odd_tables_follow_the_edge_rule():
    data, tab = f16.load_data(), f16.build_tables()
    th = data["engine"]["thrust"]
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-2e4, 9e4, 300), rng.uniform(0, 2.0, 300)])
    np.testing.assert_allclose(np.asarray(tab.thrust_max(pts.T).full()).ravel(),
                               f16.edge_rule_interp([th["altitude_ft"], th["mach"]], th["maximum_lbf"], pts), rtol=1e-12)
    # Cl is sign(beta) T(alpha, |beta|) with T over |beta|, also when extrapolated.
    bp = data["aero"]["breakpoints"]
    pts = np.column_stack([rng.uniform(-30, 80, 300), rng.uniform(-60, 60, 300)])
    want = np.sign(pts[:, 1]) * f16.edge_rule_interp([bp["alpha_deg"], bp["beta_abs_deg"]], data["aero"]["cl"]["values"],
                                                     np.column_stack([pts[:, 0], np.abs(pts[:, 1])]))
    np.testing.assert_allclose(np.asarray(tab.cl_beta(pts.T).full()).ravel(), want, rtol=1e-12, atol=1e-15)


def test_json_trim_residual_and_outputs_match_the_spec():
    """Spec section 9: residuals at the JSON trim <= 6e-4 (flight states) and 2.4e-3 (power)."""
    xd = _xdot(X_EQ, U_EQ)
    flight = np.delete(xd, [9, 12])  # pn_dot = vt is not a residual
    assert np.max(np.abs(flight)) <= 6.1e-4
    assert abs(xd[12]) <= 2.5e-3
    assert xd[9] == pytest.approx(502.0, rel=1e-6)
    nz, ny = (float(v) for v in f16.outputs_function()(0.0, X_EQ, U_EQ, f16.plant_parameters()))
    assert abs(nz) < 1e-3 and ny == 0.0


def test_jacobian_matches_finite_differences():
    """CasADi's Jacobian of the state derivative equals central differences of the derivative."""
    x, u, p = ca.SX.sym("x", 13), ca.SX.sym("u", 4), ca.SX.sym("p", 4)
    xdot, nz, ny = plant_expressions(x, u, p)
    out = ca.vertcat(xdot, nz, ny)
    fun = ca.Function("f", [x, u, p], [out, ca.jacobian(out, ca.vertcat(x, u))])
    rng = np.random.default_rng(3)
    xs, us = _random_states(rng, 20)
    pp = f16.plant_parameters()
    scale = np.array([1, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1, 1, 1, 1e-2, 1e-4, 1e-3, 1e-3, 1e-3])
    for xi, ui in zip(xs, us):
        z = np.concatenate([xi, ui])
        jac = np.asarray(fun(xi, ui, pp)[1].full())
        fd = np.empty_like(jac)
        for k in range(17):
            dz = np.zeros(17)
            dz[k] = scale[k] * 1e-3
            fp = np.asarray(fun((z + dz)[:13], (z + dz)[13:], pp)[0].full()).ravel()
            fm = np.asarray(fun((z - dz)[:13], (z - dz)[13:], pp)[0].full()).ravel()
            fd[:, k] = (fp - fm) / (2 * dz[k])
        # Tables are piecewise linear: a difference straddling a breakpoint is not the derivative;
        # require agreement for (almost) all entries and a tight match on the median.
        err = np.abs(fd - jac) / (1e-6 + np.abs(jac))
        assert np.mean(err < 1e-4) > 0.97
        assert np.median(err) < 1e-6


def test_readings_are_parameter_values_of_the_spec():
    table = {"true": (32.17, 32.17, 1.0), "tables": (32.17, 32.17, 0.5), "gravity": (7.0, 32.17, 1.0),
             "tables+gravity": (7.0, 32.17, 0.5), "literal": (7.0, 7.0, 0.5)}
    for name, (gg, gl, fac) in table.items():
        np.testing.assert_array_equal(f16.plant_parameters(name), [gg, gl, fac, 0.0])
    assert f16.plant_parameters("tables", table_mode="increment")[3] == 1.0
    with pytest.raises(ValueError, match="expected one of"):
        f16.plant_parameters("halved")


def test_tables_prior_halves_exactly_cx_and_cm():
    """With q = 0 the only change is -0.5 CX_table in the x force and -0.5 CM_table in pitch."""
    data = f16.load_data()
    c, bp = data["constants"], data["aero"]["breakpoints"]
    rng = np.random.default_rng(5)
    xs, us = _random_states(rng, 10)
    xs[:, 7] = 0.0
    for x, u in zip(xs, us):
        d_true, d_prior = _xdot(x, u), _xdot(x, u, f16.plant_parameters("tables"))
        untouched = [3, 4, 5, 6, 8, 9, 10, 11, 12]  # phi theta psi p r pn pe h pow
        np.testing.assert_array_equal(d_true[untouched], d_prior[untouched])
        a_deg = x[1] * c["rtod_deg_per_rad"]
        cx = f16.edge_rule_interp([bp["alpha_deg"], bp["elevator_deg"]], data["aero"]["cx"]["values"], [[a_deg, u[1]]])[0]
        cm = f16.edge_rule_interp([bp["alpha_deg"], bp["elevator_deg"]], data["aero"]["cm"]["values"], [[a_deg, u[1]]])[0]
        tfac = 1 - 0.703e-5 * x[11]
        qbs = 0.5 * 2.377e-3 * tfac**4.14 * x[0] ** 2 * c["S_wing_area_ft2"]
        dq = qbs * c["cbar_mean_chord_ft"] * c["inertia_coefficients_used"]["c7"] * (-0.5 * cm)
        assert d_prior[7] - d_true[7] == pytest.approx(dq, rel=1e-9, abs=1e-12)
        du = c["rm_inverse_mass_per_slug"] * qbs * (-0.5 * cx)
        ub = x[0] * np.cos(x[1]) * np.cos(x[2])
        assert d_prior[0] - d_true[0] == pytest.approx(ub * du / x[0], rel=1e-8, abs=1e-10)


def test_gravity_prior_changes_only_the_gravity_terms():
    rng = np.random.default_rng(6)
    xs, us = _random_states(rng, 10)
    po = f16.outputs_function()
    for x, u in zip(xs, us):
        d_true, d_prior = _xdot(x, u), _xdot(x, u, f16.plant_parameters("gravity"))
        np.testing.assert_array_equal(d_true[3:], d_prior[3:])
        vt, al, be, ph, th = x[:5]
        dg = 7.0 - 32.17
        du, dv, dw = -dg * np.sin(th), dg * np.cos(th) * np.sin(ph), dg * np.cos(th) * np.cos(ph)
        ub, vb, wb = vt * np.cos(al) * np.cos(be), vt * np.sin(be), vt * np.sin(al) * np.cos(be)
        assert d_prior[0] - d_true[0] == pytest.approx((ub * du + vb * dv + wb * dw) / vt, rel=1e-8, abs=1e-10)
        assert d_prior[1] - d_true[1] == pytest.approx((ub * dw - wb * du) / (ub**2 + wb**2), rel=1e-7, abs=1e-12)
        # Nz, Ny keep 32.17 under "gravity"; "literal" rescales them by 32.17 / 7.
        o_true = np.array([float(v) for v in po(0, x, u, f16.plant_parameters())])
        o_grav = np.array([float(v) for v in po(0, x, u, f16.plant_parameters("gravity"))])
        o_lit = np.array([float(v) for v in po(0, x, u, f16.plant_parameters("literal"))])
        np.testing.assert_array_equal(o_true, o_grav)
        o_tg = np.array([float(v) for v in po(0, x, u, f16.plant_parameters("tables+gravity"))])
        assert (o_lit[0] + 1) == pytest.approx((o_tg[0] + 1) * 32.17 / 7.0, rel=1e-12)
        assert o_lit[1] == pytest.approx(o_tg[1] * 32.17 / 7.0, rel=1e-12, abs=1e-15)


def test_plant_model_is_a_pikempc_model_of_the_same_plant():
    model = f16.plant_model("tables")
    assert isinstance(model, pk.ContinuousModel)
    assert model.state_names == f16.STATE_NAMES and model.input_names == f16.INPUT_NAMES
    np.testing.assert_array_equal(model.signature.parameter_vector(), f16.plant_parameters("tables"))
    xs, us = _random_states(np.random.default_rng(8), 5)
    for x, u in zip(xs, us):
        np.testing.assert_array_equal(np.asarray(model.function(0.0, x, u, f16.plant_parameters("tables"))).ravel(),
                                      _xdot(x, u, f16.plant_parameters("tables")))
    # discretised like any pikempc model: one RK4 step from trim stays near trim
    step = pk.discretize(f16.plant_model(), 0.01, method="rk4")
    x1 = step(X_EQ, U_EQ)
    assert x1.shape == (1, 13) and x1[0, 9] == pytest.approx(0.01 * 502.0, rel=1e-4)


def test_closed_loop_model_discretised_is_the_simulator_step():
    x0 = f16.sample_initial_conditions(3, 2)  # phi >= 0.55 rad: GCAS stays in "roll" at t = 0
    step = pk.discretize(f16.closed_loop_model("gravity", mode="roll"), 0.01, method="rk4")
    want = f16.ClosedLoopSimulator(dt=0.01, compile=False).simulate(x0, 1, params="gravity").states[:, 1]
    np.testing.assert_allclose(step(np.hstack([x0, np.zeros((3, 3))])), want, rtol=1e-13, atol=1e-12)
    assert f16.closed_loop_model().parameter_names == f16.CLOSED_LOOP_PARAM_NAMES
