"""The AeroBench F-16 (Stevens & Lewis tables) with its LQR inner loop and GCAS autopilot.

Plant: :func:`plant_function` ``(t, x, u, p) -> xdot`` (13 states, 4 inputs, 4 parameters) and
:func:`outputs_function` (Nz, Ny); the same plant as a ``pikempc.ContinuousModel`` is
:func:`plant_model` (e.g. ``pikempc.discretize(plant_model("tables"), 0.01)``). The true model and
the four prior readings of the spec (``"tables"``, ``"gravity"``, ``"tables+gravity"``,
``"literal"``) differ only in the parameter vector :func:`plant_parameters`. Closed loop:
:func:`closed_loop_function` (plant + LQR + GCAS command law), also as a ``pikempc.ContinuousModel``
with the mode and the gains as parameters (:func:`closed_loop_model`); simulated in batches by
:class:`ClosedLoopSimulator` (fixed-step RK4 of ``pikempc.discretize``, the mode logic on the
step grid or on the exact 1/30 s ticks, :func:`tick_schedule`) or accurately by
:func:`simulate_accurate` (adaptive, for validation).
"""

import pikempc  # noqa: F401  (sets CasADi's NumPy interoperability mode, pikempc.base.casadi_bridge)

from ._accurate import simulate_accurate
from ._autopilot import MODES, advance_modes, wrap_angle
from ._dataset import TrajectoryDataset, add_observation_noise, dataset_cache_dir, generate_dataset, sample_initial_conditions
from ._design import Q_LAT_MASTER, Q_LAT_SPEC, Q_LONG, Linearization, TrimPoint, design_gains, linearize, trim_wings_level
from ._controller import LqrGains, closed_loop_function, closed_loop_parameters, reference_gains
from ._plant import PARAM_NAMES, READINGS, outputs_function, plant_function, plant_parameters
from ._models import CLOSED_LOOP_PARAM_NAMES, CLOSED_LOOP_STATE_NAMES, closed_loop_model, plant_model
from ._simulate import INVALID_REASONS, VALIDITY_LIMITS, ClosedLoopResult, ClosedLoopSimulator, validity_bits
from ._tables import INPUT_NAMES, STATE_NAMES, build_tables, edge_rule_interp, load_data
from ._ticks import MODE_TICKS, tick_schedule

__all__ = [
    "STATE_NAMES",
    "INPUT_NAMES",
    "PARAM_NAMES",
    "READINGS",
    "MODES",
    "INVALID_REASONS",
    "VALIDITY_LIMITS",
    "validity_bits",
    "load_data",
    "build_tables",
    "edge_rule_interp",
    "plant_function",
    "outputs_function",
    "plant_parameters",
    "plant_model",
    "closed_loop_model",
    "CLOSED_LOOP_STATE_NAMES",
    "CLOSED_LOOP_PARAM_NAMES",
    "LqrGains",
    "reference_gains",
    "closed_loop_function",
    "closed_loop_parameters",
    "advance_modes",
    "wrap_angle",
    "ClosedLoopSimulator",
    "MODE_TICKS",
    "tick_schedule",
    "TrimPoint",
    "Linearization",
    "trim_wings_level",
    "linearize",
    "design_gains",
    "Q_LONG",
    "Q_LAT_SPEC",
    "Q_LAT_MASTER",
    "ClosedLoopResult",
    "simulate_accurate",
    "TrajectoryDataset",
    "sample_initial_conditions",
    "add_observation_noise",
    "generate_dataset",
    "dataset_cache_dir",
]
