"""Reach a goal past a circular obstacle under an embedded chance constraint: action-set LP vs NLP MPC.

The vehicle of PAPER.md 5.3 starts at (-1, 0) heading along +x1 towards the goal (1, 0); a disk
of radius 0.3 at the origin blocks the straight line. Both controllers use the same PIKE
embedding (M = 500) and the constraint ``P(y in disk | x, u) <= delta`` on the next state:

* **action-set LP** (PAPER.md section 4): the embedded probability of the exact indicator is
  linear in the action weights, an LP constraint (:class:`pikempc.ActionSetController` with
  :func:`pikempc.chance_constraint`); the LP's mixed policy is sampled (``action_set_lp``), or
  sampled among the weighted actions that each meet ``delta`` (``action_set_lp_feasible``,
  ``mixed="feasible"``).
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

Both forms of the embedded cost (PAPER.md section 6) run: ``runs`` holds the first seed in the
residual form (meant for control; ``runs_form``), ``runs_paper_form`` the paper form, ``all_seeds`` every run (each with
its ``form``). **Calibration**: at every visited state, under the input applied there, the
embedded probability of the exact indicator is compared with the Monte Carlo truth of the true
plant (``N_MC = 2000`` disturbance draws per state; standard error at most 0.011), per run
(``calibration``: mean absolute and max error, the pairs) and over all seeds per form and
method (``calibration_summary``); ``lp_entered_disk`` says per form whether the one-step LP's
trajectory entered the disk on each seed.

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
from pikempc.models import unicycle as uc

CENTER = np.array([0.0, 0.0])
RADIUS = 0.3
GOAL = np.array([1.0, 0.0])
START = np.array([-1.0, 0.0, np.pi / 2])
DELTA = 0.05
SHARPNESS = 20.0
GOAL_TOLERANCE = 0.1
FORMS = ("residual", "paper")  # the first is the form reported in "runs"
N_MC = 2000
PLANT = uc.true_model()


def inside(Y: np.ndarray) -> np.ndarray:
    """Exact indicator of the obstacle, vectorised over rows of Y (n, 3)."""
    return (np.linalg.norm(Y[:, :2] - CENTER, axis=1) < RADIUS).astype(np.float64)


def stage_cost(x, u, r):
    return ca.sumsqr(x[:2] - r) + 1e-3 * ca.sumsqr(u / ca.DM([1.0, 10.0]))


def build(emb: pk.KernelEmbedding, horizon: int, seed: int) -> dict[str, object]:
    lp_kw = dict(actions=uc.action_set(), cost=pk.TrackingCost([0, 1]), constraints=[pk.chance_constraint(inside, DELTA)], rng=seed)
    lp = pk.ActionSetController(emb, mixed="sample", **lp_kw)
    lp_feasible = pk.ActionSetController(emb, mixed="feasible", **lp_kw)
    chance = pk.ChanceConstraint(pk.disk(CENTER, RADIUS), delta=DELTA, sharpness=SHARPNESS, steps="all")
    problem = pk.MPCProblem(emb, horizon=horizon, stage_cost=stage_cost, n_reference=2, input_box=uc.INPUT_BOX, chance_constraints=[chance])
    mpc = pk.MPCController(problem, actions=uc.action_set())
    return {"action_set_lp": lp, "action_set_lp_feasible": lp_feasible, "mpc": mpc}


def embedding(form: str) -> pk.KernelEmbedding:
    return pk.KernelEmbedding(uc.prior_model(), kernel=pk.GaussianKernel(0.75), regularization="loo", form=form)


def monte_carlo_probability(X: np.ndarray, U: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """P(next state in the disk | x_k, u_k) of the true plant by N_MC disturbance draws per row, shape (n,)."""
    n = X.shape[0]
    W = uc.sample_disturbances(rng, n * N_MC)
    Y = PLANT(np.repeat(X, N_MC, axis=0), np.repeat(U, N_MC, axis=0), W)
    return inside(Y).reshape(n, N_MC).mean(axis=1)


def calibration(embedded: np.ndarray, truth: np.ndarray) -> dict:
    err = np.abs(np.asarray(embedded) - np.asarray(truth))
    return {
        "n_draws": N_MC,
        "mean_abs_error": float(err.mean()),
        "max_abs_error": float(err.max()),
        "max_true_probability": float(np.max(truth)),
        "steps_true_probability_above_delta": int(np.sum(truth > DELTA)),
        "pairs": [[float(a), float(b)] for a, b in zip(embedded, truth)],
        "pairs_columns": ["embedded", "monte_carlo"],
    }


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
    if method.startswith("action_set_lp"):
        # the LP's (possibly mixed) policy: E_gamma[P] = G gamma, the quantity the LP constrains
        out["policy_embedded_collision_probability"] = [float(info.details["constraint_values"][0]) for info in res.infos]
        out["mixed_policy"] = "an action sampled from the LP weights gamma (honours the constraint in expectation)"
        # steps where the policy met delta but the sampled action did not (a mixture component over delta)
        out["sampled_action_above_delta"] = [
            k for k, (p, q, f) in enumerate(zip(out["policy_embedded_collision_probability"], prob, res.fallback))
            if not f and p <= DELTA + 1e-9 and q > DELTA
        ]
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
    parser.add_argument("--quick", action="store_true", help="30 steps, 1 seed (else 40 steps, 3 seeds); both forms")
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
        for form in FORMS:
            start = time.perf_counter()
            emb = embedding(form).fit(data.X, data.U, data.Y)
            print(f"seed {seed}, {form} form: fitted M={args.M} (lambda={emb.regularization_:.2g}) in {1e3 * (time.perf_counter() - start):.1f} ms", flush=True)
            for method, ctrl in build(emb, args.horizon, seed).items():
                res = pk.simulate(PLANT, ctrl, START, n_steps, reference=reference, disturbance=uc.disturbance, rng=2000 + seed)
                H = args.horizon if method == "mpc" else 1
                summary = summarise(method, H, res, emb)
                summary["seed"] = seed
                summary["form"] = form
                summary["regularization"] = float(emb.regularization_)
                truth = monte_carlo_probability(res.states[:-1], res.inputs, np.random.default_rng([seed, 3]))
                summary["monte_carlo_collision_probability"] = truth.tolist()
                summary["calibration"] = calibration(summary["embedded_collision_probability"], truth)
                all_runs.append(summary)
                cal = summary["calibration"]
                print(
                    f"  {method:14s} goal reached {summary['goal_reached']!s:5s} (step {summary['steps_to_goal']}), "
                    f"min distance to obstacle {summary['min_distance_to_obstacle']:+.3f}, "
                    f"max embedded P(collision) {summary['max_embedded_collision_probability']:.3f} (MC max {cal['max_true_probability']:.3f}, "
                    f"|error| mean {cal['mean_abs_error']:.4f} max {cal['max_abs_error']:.4f}), "
                    f"median step {1e3 * summary['step_time_s']['median']:.2f} ms, fallbacks {summary['fallback_steps']}",
                    flush=True,
                )
                if i == 0:
                    label = {"action_set_lp": "action-set LP", "action_set_lp_feasible": "action-set LP, feasible mixing"}.get(method, f"NLP MPC H={args.horizon}") + f" ({form})"
                    shown[label] = res
                    shown_prob[label] = np.asarray(summary["embedded_collision_probability"])
                    if method.startswith("action_set_lp"):
                        shown_prob[f"action-set LP ({form}, Monte Carlo truth)"] = truth
    first = [r for r in all_runs if r["seed"] == seeds[0]]
    summary_by = {}
    for form in FORMS:
        for method in ("action_set_lp", "action_set_lp_feasible", "mpc"):
            rs = [r for r in all_runs if r["form"] == form and r["method"] == method]
            pairs = np.array([p for r in rs for p in r["calibration"]["pairs"]])
            err = np.abs(pairs[:, 0] - pairs[:, 1])
            summary_by.setdefault(form, {})[method] = {
                "mean_abs_error": float(err.mean()),
                "max_abs_error": float(err.max()),
                "n_states": int(err.size),
                "collided": [r["collided"] for r in rs],
                "true_probability_above_delta_steps": [r["calibration"]["steps_true_probability_above_delta"] for r in rs],
                "goal_reached": [r["goal_reached"] for r in rs],
            }
    result = {
        "problem": "unicycle: goal past a circular obstacle with an embedded chance constraint",
        "obstacle": {"center": CENTER.tolist(), "radius": RADIUS},
        "goal": GOAL.tolist(),
        "goal_tolerance": GOAL_TOLERANCE,
        "delta": DELTA,
        "n_steps": n_steps,
        "forms": list(FORMS),
        "runs_form": FORMS[0],
        "runs": [r for r in first if r["form"] == FORMS[0]],
        "runs_paper_form": [r for r in first if r["form"] == "paper"],
        "all_seeds": all_runs,
        "calibration_summary": summary_by,
        "calibration_definition": (
            f"embedded P(y in disk | x_k, u_k) of the exact indicator vs the true plant's by {N_MC} disturbance draws, "
            "at each visited state x_k under the applied input u_k"
        ),
        "lp_entered_disk": {form: [r["collided"] for r in all_runs if r["form"] == form and r["method"] == "action_set_lp"] for form in FORMS},
        "lp_feasible_entered_disk": {
            form: [r["collided"] for r in all_runs if r["form"] == form and r["method"] == "action_set_lp_feasible"] for form in FORMS
        },
    }
    (args.out / "unicycle_obstacle.json").write_text(json.dumps(result, indent=2))
    print("\ncalibration of the embedded collision probability (all seeds): mean / max |embedded - Monte Carlo|")
    for form, by_method in summary_by.items():
        for method, c in by_method.items():
            print(f"  {form:8s} {method:14s} {c['mean_abs_error']:.4f} / {c['max_abs_error']:.4f} over {c['n_states']} states; collided {c['collided']}")

    from pikempc.plotting import plot_obstacle_avoidance

    fig = plot_obstacle_avoidance(shown, shown_prob, CENTER, RADIUS, GOAL, DELTA, START[:2])
    fig.savefig(args.out / "unicycle_obstacle.png", dpi=120)
    print(f"wrote {args.out / 'unicycle_obstacle.json'} and {args.out / 'unicycle_obstacle.png'}")


if __name__ == "__main__":
    main()
