"""Reach a goal past a circular obstacle under an embedded chance constraint: action-set LP vs NLP MPC.

The vehicle of PAPER.md 5.3 starts at (-1, 0) heading along +x1 towards the goal (1, 0); a disk
of radius 0.3 at the origin blocks the straight line. Both controllers use the same PIKE
embedding (M = 500) and the constraint ``P(y in disk | x, u) <= delta`` on the next state:

* **action-set LP** (PAPER.md section 4): the embedded probability of the exact indicator is
  linear in the action weights, an LP constraint (:class:`pikempc.ActionSetController` with
  :func:`pikempc.chance_constraint`); the LP's mixed policy is sampled.
* **NLP MPC** (H = 10, continuous inputs): the embedded expectation of a smoothed indicator
  (``sigmoid(20 d + logit(1 - eps))`` of the signed distance ``d``, eps = 0.05: at least
  ``1 - eps`` inside the disk, so ``E[s] <= delta`` bounds the probability by ``delta / (1 - eps)``,
  an estimate for an embedding) at the first step, and the smoothed indicator on the mean
  prediction at later steps (:class:`pikempc.ChanceConstraint`).

For both, the reported per-step probability is the embedded probability of the **exact**
indicator at the applied input (an estimate; it can leave [0, 1] slightly); for the LP also the
probability of its mixed policy (``G gamma``, what the LP constrains). When the LP is
infeasible (no action meets ``delta``) issue 3's documented fallback applies: the action of least
violation.

Writes ``unicycle_obstacle.json`` and ``unicycle_obstacle.png`` into ``--out``.
Run: ``python examples/unicycle_obstacle.py --out out [--quick] [--seed N]``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import casadi as ca
import numpy as np

import pikempc as pk
from models import unicycle as uc

CENTER = np.array([0.0, 0.0])
RADIUS = 0.3
GOAL = np.array([1.0, 0.0])
START = np.array([-1.0, 0.0, np.pi / 2])
DELTA = 0.05
SHARPNESS = 20.0
GOAL_TOLERANCE = 0.1


def inside(Y: np.ndarray) -> np.ndarray:
    """Exact indicator of the obstacle, vectorised over rows of Y (n, 3)."""
    return (np.linalg.norm(Y[:, :2] - CENTER, axis=1) < RADIUS).astype(np.float64)


def stage_cost(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def build(emb: pk.KernelEmbedding, horizon: int, seed: int) -> dict[str, object]:
    lp = pk.ActionSetController(
        emb, actions=uc.action_set(), cost=pk.TrackingCost([0, 1]), constraints=[pk.chance_constraint(inside, DELTA)], mixed="sample", rng=seed
    )
    chance = pk.ChanceConstraint(pk.disk(CENTER, RADIUS), delta=DELTA, sharpness=SHARPNESS, steps="all")
    problem = pk.MPCProblem(emb, horizon=horizon, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX, chance_constraints=[chance])
    mpc = pk.MPCController(problem, actions=uc.action_set())
    return {"action_set_lp": lp, "mpc": mpc}


def summarise(method: str, horizon: int, res: pk.SimulationResult, emb: pk.KernelEmbedding) -> dict:
    pos = res.states[:, :2]
    d_goal = np.linalg.norm(pos - GOAL, axis=1)
    d_center = np.linalg.norm(pos - CENTER, axis=1)
    prob = emb.expectation(inside, res.states[:-1], res.inputs)  # at the applied inputs
    reached = np.flatnonzero(d_goal <= GOAL_TOLERANCE)
    out = {
        "method": method,
        "horizon": horizon,
        "goal_reached": bool(reached.size),
        "steps_to_goal": int(reached[0]) if reached.size else None,
        "final_distance_to_goal": float(d_goal[-1]),
        "min_distance_to_obstacle": float(np.min(d_center) - RADIUS),
        "collided": bool(np.any(d_center < RADIUS)),
        "max_embedded_collision_probability": float(np.max(prob)),
        "embedded_collision_probability": prob.tolist(),
        "delta": DELTA,
        "step_time_s": {"median": float(np.median(res.step_times)), "max": float(np.max(res.step_times))},
        "fallback_steps": int(np.sum(res.fallback)),
        "fallback": [bool(f) for f in res.fallback],
        "status": list(res.status),
        "status_counts": {s: int(sum(1 for x in res.status if x == s)) for s in sorted(set(res.status))},
    }
    if method == "action_set_lp":
        # the LP's (possibly mixed) policy: E_gamma[P] = G gamma, the quantity the LP constrains
        out["policy_embedded_collision_probability"] = [float(info.details["constraint_values"][0]) for info in res.infos]
        out["mixed_policy"] = "an action sampled from the LP weights gamma (honours the constraint in expectation)"
    if method == "mpc":
        out["max_smoothed_probability"] = float(max(info.smoothed_probability[0] for info in res.infos))
        out["smoothing"] = (
            f"sigmoid(kappa d + logit(1 - eps)) of the signed distance d, sharpness kappa = {SHARPNESS:g} per unit length, "
            f"eps = {pk.mpc.DEFAULT_EPS:g} (>= 1 - eps inside the obstacle)"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out"))
    parser.add_argument("--quick", action="store_true", help="30 steps, 1 seed (else 40 steps, 3 seeds)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--M", type=int, default=500)
    parser.add_argument("--horizon", type=int, default=10)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    n_steps = 30 if args.quick else 40
    seeds = [args.seed + k for k in range(1 if args.quick else 3)]
    reference = np.tile(GOAL, (n_steps, 1))
    all_runs: list[dict] = []
    shown: dict[str, pk.SimulationResult] = {}
    shown_prob: dict[str, np.ndarray] = {}
    for i, seed in enumerate(seeds):
        data = uc.sample_data(args.M, rng=seed)
        start = time.perf_counter()
        emb = pk.KernelEmbedding(prior=uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization="loo").fit(data.X, data.U, data.Y)
        print(f"seed {seed}: fitted M={args.M} in {1e3 * (time.perf_counter() - start):.1f} ms", flush=True)
        for method, ctrl in build(emb, args.horizon, seed).items():
            res = pk.simulate(uc.true_model(), ctrl, START, n_steps, reference=reference, disturbance=uc.disturbance, rng=2000 + seed)
            H = args.horizon if method == "mpc" else 1
            summary = summarise(method, H, res, emb)
            summary["seed"] = seed
            all_runs.append(summary)
            print(
                f"  {method:14s} goal reached {summary['goal_reached']!s:5s} (step {summary['steps_to_goal']}), "
                f"min distance to obstacle {summary['min_distance_to_obstacle']:+.3f}, "
                f"max embedded P(collision) {summary['max_embedded_collision_probability']:.3f}, "
                f"median step {1e3 * summary['step_time_s']['median']:.2f} ms, fallbacks {summary['fallback_steps']}",
                flush=True,
            )
            if i == 0:
                label = "action-set LP" if method == "action_set_lp" else f"NLP MPC H={args.horizon}"
                shown[label] = res
                shown_prob[label] = np.asarray(summary["embedded_collision_probability"])
                if method == "action_set_lp":
                    shown_prob["action-set LP (mixed policy, G gamma)"] = np.asarray(summary["policy_embedded_collision_probability"])
    first = [r for r in all_runs if r["seed"] == seeds[0]]
    result = {
        "problem": "unicycle: goal past a circular obstacle with an embedded chance constraint",
        "obstacle": {"center": CENTER.tolist(), "radius": RADIUS},
        "goal": GOAL.tolist(),
        "goal_tolerance": GOAL_TOLERANCE,
        "delta": DELTA,
        "n_steps": n_steps,
        "runs": first,
        "all_seeds": all_runs,
    }
    (args.out / "unicycle_obstacle.json").write_text(json.dumps(result, indent=2))

    from pikempc.plotting import plot_obstacle_avoidance

    fig = plot_obstacle_avoidance(shown, shown_prob, CENTER, RADIUS, GOAL, DELTA, START[:2])
    fig.savefig(args.out / "unicycle_obstacle.png", dpi=120)
    print(f"wrote {args.out / 'unicycle_obstacle.json'} and {args.out / 'unicycle_obstacle.png'}")


if __name__ == "__main__":
    main()
