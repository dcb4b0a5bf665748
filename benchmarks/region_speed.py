"""Speed of the attraction-region map: one batched integration vs a per-point ODE loop.

A 101 × 101 (β, p) slice with the LQR + Kalman estimator (unsteady model, α0 = 40°), through
``attraction_mask`` (BatchedLatDir, exact discretisation, the estimator and the policy
evaluated on the whole lattice at once), by both criteria: ``task`` (30 s of flight, the
envelope, Bryson LQR as before) and ``convergence`` (the paper's minimum-energy LQR, flown
10 × its slowest closed-loop time constant with no envelope, developed-sideslip starts in the
auto window: the defaults of ``highalpha regions``).

Each map is timed twice in the same run: ``fast`` (the default of ``attraction_mask``: rows
leave the batch once their class is known, :class:`~highalpha_env.analysis.regions.LinearClosedLoop`)
and ``full`` (``fast=False``: every row flown for the whole horizon), and the two masks are
compared point by point (``masks_equal``). Targets: the fast task map ≤ 1.5 s, the fast
convergence map ≤ 4 × the fast task map (CPU). Wall and CPU (process) times are both
reported: on a shared machine the CPU time is the figure to compare. The per-point reference
is what a user would write without the batch: for each point, ``scipy.integrate.solve_ivp``
over each control period with the same actuator and estimator code, timed on a subsample in
the same run (against the full task map, the batch without early settling).

    python benchmarks/region_speed.py --json [--no-full]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from scipy.integrate import solve_ivp

from agents.linear import LQRPolicy
from agents.registry import make_controller
from highalpha_env.analysis.regions import Slice, attraction_mask, auto_bounds
from highalpha_env.rollout import make_core


def per_point(core, policy, x0, duration_s=30.0):
    """One initial condition, the plant integrated by solve_ivp over each control period."""
    obs = core.reset(x0[None])
    state = None  # the estimator's state, SB3's explicit convention
    dyn, dt = core.dyn, core.dt
    x = x0.copy()
    delta = np.zeros(2)
    for _ in range(round(duration_s / dt)):
        a, state = policy.predict(obs, state=state, deterministic=True)
        cmd = core.action_to_command_rad(a)
        d1 = core.actuators.step(delta[None], np.atleast_2d(cmd), dt)[0]
        sol = solve_ivp(lambda t, z: dyn.A @ z + dyn.B @ (delta + (d1 - delta) * t / dt), (0, dt), x,
                        rtol=1e-8, atol=1e-10)
        x, delta = sol.y[:, -1], d1
        obs = np.concatenate([x[:4], delta])[None]
    return x


def timed(fn):
    """(result, wall s, CPU s) of ``fn()``."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--grid", type=int, default=101)
    ap.add_argument("--subsample", type=int, default=5, help="points timed with the per-point loop")
    ap.add_argument("--no-full", action="store_true", help="skip the full-horizon references (fast maps only)")
    a = ap.parse_args()
    core = make_core("unsteady", 40.0)
    policy = LQRPolicy(core, weights="bryson")
    sl = Slice.make("beta,p", None, a.grid)
    conv_core = make_core("unsteady", 40.0, envelope=False)
    conv_pol = make_controller("lqr", conv_core)
    csl = Slice.make("beta,p", auto_bounds(conv_core.dyn, "beta,p", lag_start="quasi-steady"), a.grid,
                     conv_core.state_names, "quasi-steady")
    maps = {}
    for fast in (True, False) if not a.no_full else (True,):
        key = "fast" if fast else "full"
        maps["task", key] = timed(lambda: attraction_mask(policy, core, sl, "task", fast=fast))
        maps["convergence", key] = timed(lambda: attraction_mask(conv_pol, conv_core, csl, "convergence",
                                                                 fast=fast, return_horizon=True))
    H = maps["convergence", "fast"][0][1]
    X = sl.points(core.state_names)
    idx = np.random.default_rng(0).choice(len(X), a.subsample, replace=False)
    single = make_core("unsteady", 40.0)
    pol1 = LQRPolicy(single, weights="bryson")
    t0 = time.perf_counter()
    for i in idx:
        per_point(single, pol1, X[i])
    t_loop = (time.perf_counter() - t0) / a.subsample

    def block(crit, key):
        m, wall, cpu = maps[crit, key]
        m = m[0] if crit == "convergence" else m
        return {"total_s": round(wall, 3), "cpu_s": round(cpu, 3), "attraction_fraction": float(m.mean())}

    task, conv = block("task", "fast"), block("convergence", "fast")
    out = {"grid": a.grid, "points": len(X), "duration_s": 30.0, "horizon_s": H,
           "task": task, "convergence": conv,
           "convergence_to_task_cpu": round(conv["cpu_s"] / task["cpu_s"], 2),
           "solve_ivp_per_point_s": round(t_loop, 3)}
    ref = maps.get(("task", "full"))
    if ref is not None:
        out["task_full"], out["convergence_full"] = block("task", "full"), block("convergence", "full")
        out["masks_equal"] = {"task": bool(np.array_equal(maps["task", "fast"][0], maps["task", "full"][0])),
                              "convergence": bool(np.array_equal(maps["convergence", "fast"][0][0],
                                                                 maps["convergence", "full"][0][0]))}
        out["fast_speedup_cpu"] = {"task": round(out["task_full"]["cpu_s"] / task["cpu_s"], 1),
                                   "convergence": round(out["convergence_full"]["cpu_s"] / conv["cpu_s"], 1)}
        out["full_convergence_to_task_cpu"] = round(out["convergence_full"]["cpu_s"] / out["task_full"]["cpu_s"], 2)
        per = out["task_full"]["total_s"] / len(X)
        out["batched_per_point_ms"] = round(1e3 * per, 4)
        out["speedup"] = round(t_loop / per, 1)  # the batch alone (full task map) vs the per-point loop
    out["targets"] = {"task<=1.5s": task["cpu_s"] <= 1.5, "convergence<=4x_task_cpu": conv["cpu_s"] <= 4 * task["cpu_s"]}
    if "speedup" in out:
        out["targets"]["speedup>=100"] = out["speedup"] >= 100
        out["targets"]["masks_equal"] = all(out["masks_equal"].values())
    print(json.dumps(out, indent=2) if a.json else out)


if __name__ == "__main__":
    main()
