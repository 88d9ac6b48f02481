"""
A first model in five minutes
=============================

The README's first model: a damped oscillator ``m q'' = -b q' - k q`` whose prior forgets the
damping. 100 measured transitions in a small box correct the prior there; far from the data
the embedding gives the prior back.
"""

import casadi as ca
import matplotlib.pyplot as plt
import numpy as np

import pikempc as pk

oscillator = pk.ContinuousModel(
    lambda t, x, u, p: ca.vertcat(x[1], (-p["b"] * x[1] - p["k"] * x[0]) / p["m"]),
    states=["q", "qd"],
    parameters={"m": 1.0, "k": 1.0, "b": 0.5},
)
true = pk.discretize(oscillator, dt=0.1, method="rk4", substeps=10)
prior = true.with_parameters(b=0.0)  # the wrong prior: no damping

X = pk.uniform_box([-0.15, -0.15], [0.15, 0.15], 100, rng=0)
data = pk.sample_transitions(true, X, noise_std=1e-5, rng=1)

pike = pk.KernelEmbedding(prior=prior, kernel=pk.GaussianKernel(0.2), regularization=1e-4)
pike.fit(data.X, None, data.Y)  # U = None: an autonomous system
print(pike)

# %%
# Roll the mean prediction forward from one initial state and compare it with the true system
# and with the prior alone.

x0 = np.array([[0.1, 0.1]])
trajectories = {
    "true": true.rollout(x0, 100)[0],
    "prior (no damping)": prior.rollout(x0, 100)[0],
    "PIKE": pike.rollout(x0, n_steps=100)[0],
}
fig, ax = plt.subplots(figsize=(5, 4))
for (name, trajectory), style in zip(trajectories.items(), ["-", ":", "--"]):
    ax.plot(trajectory[:, 0], trajectory[:, 1], style, label=name)
ax.plot(data.X[:, 0], data.X[:, 1], ".", color="0.7", label="data", zorder=0)
ax.set_xlabel("q")
ax.set_ylabel("q'")
ax.legend()
ax.set_title("100-step rollouts")
print("max error of the PIKE rollout:", np.abs(trajectories["PIKE"] - trajectories["true"]).max())

# %%
# The embedding gives the expectation of any cost of the next state, here the probability
# that ``|q|`` exceeds 0.1, and falls back to the prior far from the data.

p_far = pike.expectation(lambda Y: (np.abs(Y[:, 0]) > 0.1).astype(float), x0)
far = np.array([[3.0, -3.0]])
print("P(|q| > 0.1 after one step):", p_far)
print("far from the data, PIKE == prior:", np.allclose(pike.predict(far), prior(far)))
