"""
MPC on a physics-informed embedding
===================================

A cart with quadratic drag tracks a moving position target. The prior has the wrong mass and no
drag; 300 measured transitions correct it. The same H = 10 MPC (force limit, force-rate limit, a
soft speed limit) runs once on the embedding and once on the prior alone. A shorter version of
``examples/quickstart_mpc.py``.
"""

import matplotlib.pyplot as plt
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
embedding = pk.KernelEmbedding(prior, kernel=pk.GaussianKernel(0.5), regularization="loo")
embedding.fit(data.X, data.U, data.Y)
print(embedding)

# %%
# The closed loops: the same problem on either prediction model.

target = 1.5 * np.sin(0.05 * np.arange(60))[:, None]  # one target position per step
results = {}
for name, prediction_model in [("PIKE", embedding), ("prior only", prior)]:
    problem = pk.MPCProblem(
        prediction_model,
        horizon=10,
        stage_cost=pk.TrackingCost([0]),  # (q - target)^2
        input_box=pk.InputBox([-2.0], [2.0]),
        input_rate=[0.5],  # |F_k - F_{k-1}| <= 0.5
        state_constraints=[pk.state_box([-np.inf, -0.6], [np.inf, 0.6], soft=True)],
    )
    results[name] = pk.simulate(plant, pk.MPCController(problem), x0=[0.0, 0.0], n_steps=40, reference=target)
    print(f"{name:10s}: tracking error {np.sum(results[name].tracking_errors()):.4f}")

# %%
# Position against the target, and the force applied.

fig, (ax_q, ax_u) = plt.subplots(2, 1, sharex=True, figsize=(6, 5))
t = results["PIKE"].time
ax_q.plot(t[1:], target[: len(t) - 1, 0], "k:", label="target")
for name, result in results.items():
    ax_q.plot(t, result.states[:, 0], label=name)
    ax_u.step(t[:-1], result.inputs[:, 0], where="post", label=name)
ax_q.set_ylabel("q")
ax_u.set_ylabel("F")
ax_u.set_xlabel("t [s]")
ax_q.legend()

# %%
# :meth:`~pikempc.SimulationResult.plot` draws states, inputs, costs, step times and, for a
# controller on an embedding, the data support along the run.

results["PIKE"].plot()
