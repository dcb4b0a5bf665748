"""How much of the nonlinear ceiling's (β, p) slice ``nmpc-ceiling`` recovers, along the ceiling's rays.

    python tools/nmpc_slice.py [--rays 0,1,2,3] [--fractions 0.5,0.75,1] [--observe full]
        [--json out/nmpc_slice.json]
    python tools/nmpc_slice.py --merge out/a.json out/b.json --json docs/results/nmpc_slice.json

The rays are those of ``docs/results/nonlinear_ceiling.json`` (``slice_beta_p``: from trim in
(β/β_lim, p/p_lim) of the envelope, r = φ = 0, lag states 0, each with its recoverable extent s*
found by bisection). ``nmpc-ceiling`` (agents.nmpc.ceiling_nmpc) is flown for the env's 30 s
from the probes s = f · s* for each ``--fractions`` f on each ray, with the true state
(``--observe full``, the ceiling's information) or the default measured observation. Per ray the
coverage is bounded below by the largest probed fraction from which it recovers with every
smaller probe recovered too (the probes are a lattice along the ray, not a bisection: the bound
is as coarse as the fractions). Slow: each flight starts with a ceiling solve (~0.5 min) and its
real-time iterations take ~1 min per 30 s flight on this machine; ``--rays`` splits the work.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.nmpc import ceiling_nmpc  # noqa: E402
from highalpha_env.analysis.recoverable_nonlinear import constraint_limits  # noqa: E402
from highalpha_env.rollout import fly, make_core  # noqa: E402


def probes(rays, fractions, state_names, limits):
    """(M, n) start states and their (ray, fraction) labels, SI/rad."""
    ib, ip = state_names.index("beta"), state_names.index("p")
    X, labels = [], []
    for ray in rays:
        th = np.radians(ray["angle_deg"])
        for f in fractions:
            x = np.zeros(len(state_names))
            s = f * ray["extent"]
            x[ib], x[ip] = s * np.cos(th) * limits["beta"], s * np.sin(th) * limits["p"]
            X.append(x)
            labels.append((ray["angle_deg"], f))
    return np.array(X), labels


def ray_bounds(rows):
    """Per ray: the largest fraction recovered with every smaller probe recovered (0 if none)."""
    out = {}
    for angle in sorted({r["angle_deg"] for r in rows}):
        got = 0.0
        for r in sorted((r for r in rows if r["angle_deg"] == angle), key=lambda r: r["fraction"]):
            if not r["success"]:
                break
            got = r["fraction"]
        out[f"{angle:g}"] = got
    return out


def area_bound(rays, bounds):
    """Lower bound of the covered share of the slice's area: the polygon through f·s* over the polygon
    through s* (rays and their mirror images through trim; normalised coordinates), f per ray."""
    def area(radii):
        th = np.radians([r["angle_deg"] for r in rays])
        th, rad = np.r_[th, th + np.pi], np.r_[radii, radii]  # the model is odd in the state
        order = np.argsort(th)
        th, rad = th[order], rad[order]
        return 0.5 * np.sum(rad * np.roll(rad, -1) * np.sin(np.roll(th, -1) - th))  # triangles from trim
    full = np.array([r["extent"] for r in rays])
    got = full * np.array([bounds.get(f"{r['angle_deg']:g}", 0.0) for r in rays])
    return float(area(got) / area(full))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--alpha", type=float, default=40.0)
    ap.add_argument("--rays", default=None, help="ray indices of the ceiling's slice (default all)")
    ap.add_argument("--fractions", default="0.5,0.75,1", help="probes along each ray, fractions of its extent")
    ap.add_argument("--observe", choices=("full", "measured"), default="full")
    ap.add_argument("--ceiling", default=str(ROOT / "docs/results/nonlinear_ceiling.json"))
    ap.add_argument("--merge", nargs="+", metavar="JSON", help="join runs of this tool (other rays, same settings)")
    ap.add_argument("--json", default="out/nmpc_slice.json")
    a = ap.parse_args(argv)
    cmd = "python tools/nmpc_slice.py " + " ".join(sys.argv[1:] if argv is None else argv)
    ceiling = json.loads(Path(a.ceiling).read_text())
    rays = ceiling.get("slice_beta_p", {}).get("rays")
    if a.merge:
        parts = [json.loads(Path(p).read_text()) for p in a.merge]
        for p, d in zip(a.merge, parts):
            for k in ("alpha_deg", "observe", "fractions", "ceiling_command"):
                if d[k] != parts[0][k]:
                    raise SystemExit(f"{p}: {k} = {d[k]!r}, but {a.merge[0]} has {parts[0][k]!r}")
        out = {**parts[0], "command": cmd, "part_commands": [d["command"] for d in parts],
               "rows": sorted((r for d in parts for r in d["rows"]), key=lambda r: (r["angle_deg"], r["fraction"]))}
        out.pop("rays_run", None)
    else:
        fractions = [float(f) for f in a.fractions.split(",")]
        if not fractions or any(not 0 < f <= 1 for f in fractions):
            raise SystemExit(f"--fractions {a.fractions!r}: comma-separated numbers in (0, 1]")
        if not rays:
            raise SystemExit(f"{a.ceiling} has no slice_beta_p: run tools/nonlinear_ceiling.py --rays first")
        idx = list(range(len(rays))) if a.rays is None else [int(i) for i in a.rays.split(",")]
        if any(not 0 <= i < len(rays) for i in idx):
            raise SystemExit(f"--rays {a.rays!r}: indices in 0..{len(rays) - 1}")
        core = make_core("nonlinear", a.alpha, observe=a.observe)
        X, labels = probes([rays[i] for i in idx], fractions, core.state_names,
                           constraint_limits(core.dyn, "envelope"))
        t0 = time.perf_counter()
        rows = []
        for x, (angle, f) in zip(X, labels):  # one row at a time: a failed flight is reported, not lost
            fl = fly(ceiling_nmpc(core), core, x[None])
            rows.append({"angle_deg": angle, "fraction": f, "beta_deg": float(np.degrees(x[0])),
                         "p_dps": float(np.degrees(x[1])), "success": bool(fl.success[0]),
                         "departure_time_s": None if not np.isfinite(fl.departure_time_s[0])
                         else round(float(fl.departure_time_s[0]), 2)})
            print(rows[-1], f"[{time.perf_counter() - t0:.0f} s]", flush=True)
        out = {"command": cmd, "alpha_deg": a.alpha, "observe": a.observe, "fractions": fractions,
               "ceiling_command": ceiling["command"], "rays_run": idx, "rows": rows,
               "wall_s": round(time.perf_counter() - t0, 1)}
    out["coverage_lower_bound_per_ray"] = ray_bounds(out["rows"])
    if rays and all(f"{r['angle_deg']:g}" in out["coverage_lower_bound_per_ray"] for r in rays):
        out["area_coverage_lower_bound"] = area_bound(rays, out["coverage_lower_bound_per_ray"])
    out["probes_recovered"] = [sum(r["success"] for r in out["rows"]), len(out["rows"])]
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(out, indent=1))
    print(json.dumps(out["coverage_lower_bound_per_ray"]), f"wrote {a.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
