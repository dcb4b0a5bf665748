"""Speed of the MPC baseline: one decision (median and worst, µs) and a whole region map, as JSON.

Usage::

    PYTHONPATH=. python benchmarks/mpc_speed.py [--grid 21] [--duration 30] [--json out.json]

* ``decision``: the time of every QP the policy solved while flying the map (the solver call
  only, DAQP by default, warm-started; decisions taken by the unconstrained shortcut cost no QP
  and are counted separately), and the map's wall time per decision of one row.
* ``map``: the (β, p) slice at α0 = 40° (unsteady model), ``grid × grid`` cell centres over the
  env's departure envelope with the other states zero (the region maps' default lattice),
  flown for ``duration`` s by the batched core (``BatchedLatDir``, the env's task criterion,
  :func:`highalpha_env.analysis.regions.attraction_mask` with ``criterion="task"``): the whole
  wall time, its CPU (process) time and the recovered fraction.

Timings depend on the machine and its load; the JSON records the host's CPU count and load.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from agents.mpc import MPCPolicy
from highalpha_env.analysis.regions import Slice, attraction_mask
from highalpha_env.env import BatchedLatDir


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid", type=int, default=21, help="lattice points per axis (default 21)")
    ap.add_argument("--duration", type=float, default=30.0, help="flight time per point, s (default 30)")
    ap.add_argument("--model", default="unsteady", help="aerodynamic model (default unsteady)")
    ap.add_argument("--alpha", type=float, default=40.0, help="α0, deg (default 40)")
    ap.add_argument("--solver", default="daqp", help="QP solver of MPCPolicy (default daqp)")
    ap.add_argument("--json", help="write the result here as well as to stdout")
    args = ap.parse_args(argv)

    core = BatchedLatDir(model=args.model, alpha0=args.alpha, duration_s=args.duration)
    t0 = time.perf_counter()
    pol = MPCPolicy(core, solver=args.solver)
    build_s = time.perf_counter() - t0
    sl = Slice.make(("beta", "p"), grid=args.grid)
    t0, c0 = time.perf_counter(), time.process_time()
    ok = attraction_mask(pol, core, sl, "task", horizon_s=args.duration)
    map_s, map_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    st = pol.stats
    solve_us = np.asarray(st["solve_s"]) * 1e6
    decisions = args.grid ** 2 * round(args.duration / pol.decision_period_s)
    out = {
        "model": args.model, "alpha0_deg": args.alpha, "solver": args.solver, "grid": args.grid, "duration_s": args.duration,
        "slice": list(sl.names), "bounds": sl.bounds_json(),
        "horizon_s": pol.horizon_s, "knots": pol.M, "decision_period_s": pol.decision_period_s,
        "build_s": build_s,
        "decision": {
            "qp_solves": st["qp_solves"], "unconstrained_decisions": st["unconstrained"],
            "qp_median_us": float(np.median(solve_us)) if len(solve_us) else None,
            "qp_p90_us": float(np.percentile(solve_us, 90)) if len(solve_us) else None,
            "qp_worst_us": float(solve_us.max()) if len(solve_us) else None,
            "qp_max_iterations": st["iterations_max"], "max_iter_reached": st["max_iter_reached"],
            "fallbacks": st["fallbacks"],
            "mean_per_decision_us": map_s / decisions * 1e6,
        },
        "map": {"wall_s": map_s, "cpu_s": map_cpu_s, "points": args.grid ** 2,
                "recovered_fraction": float(np.mean(ok))},
        "host": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0], "python": platform.python_version()},
    }
    text = json.dumps(out, indent=2)
    print(text)
    if args.json:
        with open(args.json, "w") as f:
            f.write(text + "\n")


if __name__ == "__main__":
    main()
