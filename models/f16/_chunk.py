"""Several RK4 steps of the F-16 closed loop, batched, in one CasADi call.

The step is ``pikempc.discretize`` (RK4) of the closed loop in a time scaled by the step length
``h``: ``dx/ds = h f(x)`` over ``s in [0, 1]`` (the closed loop is autonomous), so that one compiled
step takes any ``h`` as its first parameter; this is what lets a step be split at a mode tick. A
*chunk* chains ``m`` such steps over a batch of ``n`` trajectories (the mode held), and is
evaluated into preallocated numpy buffers: one call per segment of :func:`tick_schedule` instead
of one per step removes most of the per-step Python and conversion overhead.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

import pikempc as pk

from ._models import CLOSED_LOOP_PARAM_NAMES, CLOSED_LOOP_STATE_NAMES, closed_loop_model

__all__ = ["scaled_step", "Chunk"]


def scaled_step(substeps: int = 1) -> ca.Function:
    """``x_next = step(x, u, p)``: ``substeps`` RK4 sub-steps over a step of length ``p[0]``.

    ``u`` is empty and ``p = [h; is_roll; is_pull; closed-loop parameters]``, i.e. the step
    length ``h`` (s) then :data:`pikempc.models.f16.CLOSED_LOOP_PARAM_NAMES`.
    """
    cl = closed_loop_model()
    defaults = dict(zip(CLOSED_LOOP_PARAM_NAMES, cl.signature.parameter_vector().tolist()))
    f = cl.function

    def rhs(t, x, u, p):
        return p["h"] * f(p["h"] * t, x, u, ca.vertcat(*(p[n] for n in CLOSED_LOOP_PARAM_NAMES)))

    model = pk.ContinuousModel(rhs, states=CLOSED_LOOP_STATE_NAMES, parameters={"h": 1.0, **defaults},
                               name="f16_closed_loop_scaled")
    return pk.discretize(model, 1.0, method="rk4", substeps=substeps).function


class Chunk:
    """``m`` chained steps of ``step`` over ``n`` trajectories, called with numpy arrays.

    Parameters
    ----------
    step : casadi.Function
        A step of :func:`scaled_step` (or its compiled form).
    n, m : int
        Trajectories and steps.
    n_threads : int
        Threads of the map over trajectories (1: serial).
    """

    def __init__(self, step: ca.Function, n: int, m: int, n_threads: int = 1) -> None:
        n_x, n_p = step.size1_in(0), step.size1_in(2)
        x0, p, h = ca.MX.sym("x", n_x, n), ca.MX.sym("p", n_p - 1, n), ca.MX.sym("h", m)
        mapped = step.map(n, "thread", n_threads) if n_threads > 1 else step.map(n)
        no_input = ca.MX(0, n)
        x, xs = x0, []
        for i in range(m):
            x = mapped(x, no_input, ca.vertcat(ca.repmat(h[i], 1, n), p))
            xs.append(x)
        self.function = ca.Function(f"f16_chunk_{n}_{m}", [x0, p, h], [ca.horzcat(*xs)])
        self.shape = (m, n, n_x)
        buffer, self._trigger = self.function.buffer()
        self._buffer = buffer  # keeps the argument and result memory alive
        self._x, self._p = np.zeros((n, n_x)), np.zeros((n, n_p - 1))
        self._h, self._out = np.zeros(m), np.zeros(m * n * n_x)
        for i, arg in enumerate((self._x, self._p, self._h)):
            buffer.set_arg(i, memoryview(arg))
        buffer.set_res(0, memoryview(self._out))

    def __call__(self, x: np.ndarray, p: np.ndarray, h: np.ndarray) -> np.ndarray:
        """States after each step, shape (m, n, n_x), from ``x`` (n, n_x), ``p`` (n, n_p - 1), ``h`` (m,).

        Rows of ``x`` and ``p`` are trajectories (C order is CasADi's column-major of the
        transposes, so no conversion is needed).
        """
        self._x[...], self._p[...], self._h[...] = x, p, h
        self._trigger()
        return self._out.reshape(self.shape).copy()
