"""Quickstart: a new plant and its prior, data, a physics-informed embedding, an MPC and a closed loop.

A cart with quadratic drag (unknown to the prior, which also has the wrong mass) tracks a moving
position target under a force limit, a force-rate limit and a speed limit.
"""

import numpy as np

import pikempc as pk


def cart(t, x, u, p):  # states: position, velocity; input: force
    return [x[1], (u[0] - p["drag"] * x[1] * abs(x[1])) / p["mass"]]


model = pk.ContinuousModel(cart, states=["q", "v"], inputs=["F"], parameters={"mass": 1.0, "drag": 0.8})
plant = pk.discretize(model, dt=0.1)  # RK4 step
prior = plant.with_parameters(mass=1.2, drag=0.0)  # what physics alone predicts

rng = np.random.default_rng(0)
X = pk.uniform_box([-2.0, -1.0], [2.0, 1.0], 300, rng)
U = pk.uniform_box([-2.0], [2.0], 300, rng)
data = pk.sample_transitions(plant, X, U, noise_std=1e-3, rng=rng)
embedding = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.5), regularization="loo").fit(data.X, data.U, data.Y)

target = 1.5 * np.sin(0.05 * np.arange(80))[:, None]  # one target position per step
errors = {}
for name, prediction_model in [("PIKE", embedding), ("prior only", prior)]:
    problem = pk.MPCProblem(
        prediction_model,
        horizon=10,
        stage_cost=pk.TrackingCost([0]),  # (q - target)^2
        input_box=pk.InputBox([-2.0], [2.0]),
        input_rate=[0.5],  # |F_k - F_{k-1}| <= 0.5
        state_constraints=[pk.state_box([-np.inf, -0.6], [np.inf, 0.6])],  # |v| <= 0.6 (exact penalty)
    )
    result = pk.simulate(plant, pk.MPCController(problem), x0=[0.0, 0.0], n_steps=60, reference=target)
    errors[name] = float(np.sum(result.tracking_errors()))
    print(f"{name:10s}: tracking error {errors[name]:.4f}, max |v| {np.max(np.abs(result.states[:, 1])):.3f}, "
          f"median step {1e3 * np.median(result.step_times):.1f} ms, solver status {set(result.status)}")
