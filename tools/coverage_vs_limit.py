"""Coverage vs the limit: every controller against the open-loop controllable region.

    python tools/coverage_vs_limit.py [--grid 11] [--alpha 40] [--models unsteady,nonlinear]
                                      [--controllers lqr,lqr-bryson,place,mpc,sac,ppo[,mpc-envelope]]
                                      [--json out/coverage_vs_limit.json] [--plot out/coverage_vs_limit.png]
                                      [--no-progress]

The controllable region (rate limits on, TV + aileron) is what any admissible deflection
history can bring back to trim; a controller's **coverage** |attraction ∩ controllable| /
|controllable| says how much of that possible it achieves. For each plant (``--models``, at
``--alpha``), each controller (designed on, or for ``sac``/``ppo`` the shipped policy trained on,
that plant) and each of the slices (β, p) and (β, r), on one ``grid × grid`` lattice for every
controller:

* ``convergence``: :func:`highalpha_env.analysis.cases.run_regions` in the defaults of ``highalpha
  regions`` (convergence criterion, developed sideslip, estimator at the measured states, auto
  window of 1.3 × the controllable region's extent): ``coverage``, the window fraction, the
  flight time (10 × the slowest closed-loop time constant of the controller's own design loop,
  the MPC's unconstrained loop included; a learned policy as long as the paper's ``lqr``) and
  the points attracted outside the controllable region (0 unless something is wrong);
* ``task``: the same lattice size in the convention of ``eval.py``'s ``attraction_fraction``
  (the env's task: 1° box within 30 s, never past the departure limits; departure-envelope
  window, sudden sideslip), where the controllable region fills the window, so the attraction
  fraction is also the task coverage.

The nonlinear plant's controllable region is that of its linearisation at β = 0 (the
unsteady model's): no exact region of the nonlinear plant is computed, so its coverage is of an
upper bound that is not the nonlinear plant's own.

JSON (``out/coverage_vs_limit.json``): ``{"alpha", "grid", "models", "controllers", "policies":
{name: {"path", "steps", "seed", "sha256"}} (the shipped learned policies used), "cases": [{"model",
"controller", "slice", "criterion", ...highalpha regions JSON (docs/design.md)..., "wall_s"} |
{"model", "controller", "slice", "criterion", "error"}], "wall_s", "host"}``. Figure: coverage bars
per plant, and the unsteady plant's convergence regions of every controller over the
controllable boundary.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

#: ``mpc-envelope`` is left out by default: its soft limits make each QP several times slower than the
#: MPC's (``benchmarks/mpc_speed.py``; add it with ``--controllers``)
DEFAULT_CONTROLLERS = "lqr,lqr-bryson,place,mpc,sac,ppo"
SLICES = ("beta,p", "beta,r")
#: (criterion, bounds, lag_start): the regions defaults, and eval.py's task lattice
CONVENTIONS = {"convergence": ("convergence", "auto", "quasi-steady"), "task": ("task", "envelope", "zero")}
COLORS = {"lqr": "tab:blue", "lqr-bryson": "tab:cyan", "place": "tab:orange", "sac": "tab:green", "ppo": "tab:red",
          "mpc": "tab:purple", "mpc-envelope": "tab:pink"}


def policy_record(name: str, model: str, alpha: float) -> dict:
    """Which shipped policy a learned controller is (path, training steps, seed, sha256 of the zip)."""
    from agents.rl.policy import pretrained_path

    z = pretrained_path(name, model, alpha)
    meta = json.loads(z.with_suffix(".json").read_text()) if z.with_suffix(".json").is_file() else {}
    root = Path(__file__).resolve().parents[1]  # relative to the checkout: the JSON is committed
    return {"path": str(z.relative_to(root)) if z.is_relative_to(root) else str(z), "steps": meta.get("steps"), "seed": meta.get("seed"),
            "sha256": hashlib.sha256(z.read_bytes()).hexdigest()[:16]}


def study(alpha=40.0, grid=11, models=("unsteady", "nonlinear"), controllers=DEFAULT_CONTROLLERS.split(","),
          progress=True, log=print):
    """Every case of the module docstring; returns (JSON dict, {(model, slice): (sl, ctrl, {name: att})})."""
    from tqdm import tqdm

    from agents.registry import SHIPPED, check_controller_name
    from highalpha_env.analysis.cases import run_regions

    for c in controllers:
        check_controller_name(c)
    cases = [(m, c, s, k) for m in models for c in controllers for s in SLICES for k in CONVENTIONS]
    out = {"alpha": float(alpha), "grid": int(grid), "models": list(models), "controllers": list(controllers),
           "slices": list(SLICES), "conventions": {k: dict(zip(("criterion", "bounds", "lag_start"), v))
                                                   for k, v in CONVENTIONS.items()},
           "policies": {}, "cases": []}
    for m in models:
        for c in controllers:
            if c in SHIPPED:
                out["policies"][f"{c}_{m}"] = policy_record(c, m, alpha)
    maps = {}
    bar = tqdm(cases, disable=not progress, unit="map", dynamic_ncols=True)
    for m, c, s, k in bar:
        bar.set_description(f"{m} {c} {s} {k}")
        crit, bounds, lag = CONVENTIONS[k]
        t0 = time.perf_counter()
        head = {"model": m, "controller": c, "slice": s.split(","), "convention": k}
        try:
            res, sl, ctrl, att = run_regions(alpha, m, c, slice_=s, grid=grid, bounds=bounds, criterion=crit,
                                             lag_start=lag, return_masks=True)
        except (ValueError, np.linalg.LinAlgError) as e:  # a design impossible on this model
            out["cases"].append({**head, "error": str(e)})
            log(f"{m} {c} {s} {k}: error: {e}")
            continue
        out["cases"].append({**head, **res, "wall_s": round(time.perf_counter() - t0, 1)})
        if k == "convergence":
            maps.setdefault((m, s), (sl, ctrl, {}))[2][c] = att
        bar.write(f"{m:>9} {c:>12} {s:>6} {k:>11}: coverage {res['coverage']:.3f}, attraction "
                  f"{res['attraction_fraction']:.3f}, outside {res['attracted_outside_controllable']}, "
                  f"H {res['horizon_s']:g} s [{time.perf_counter() - t0:.0f} s]")
    return out, maps


def table(out: dict) -> str:
    """The printed table: per plant and controller, coverage (convergence) and task attraction in both slices."""
    idx = {(c["model"], c["controller"], ",".join(c["slice"]), c["convention"]): c for c in out["cases"]}
    lines = [f"α0 = {out['alpha']:g}°, {out['grid']} × {out['grid']} lattice per slice; coverage = convergence "
             "attraction ∩ controllable / controllable (regions defaults); task = eval.py's task attraction "
             "(envelope window, sudden sideslip)", "",
             "| plant | controller | coverage (β, p) | coverage (β, r) | task (β, p) | task (β, r) | horizon s |",
             "|---|---|---|---|---|---|---|"]
    for m in out["models"]:
        for c in out["controllers"]:
            cells, H = [], "-"
            for k, key in (("convergence", "coverage"), ("task", "attraction_fraction")):
                for s in SLICES:
                    e = idx.get((m, c, s, k), {"error": "not run"})
                    cells.append("error" if "error" in e else f"{e[key]:.3f}")
                    if k == "convergence" and "horizon_s" in e:
                        H = f"{e['horizon_s']:g}"
            name = f"**{c}**" if c == "mpc" else c
            lines.append(f"| {m} | {name} | " + " | ".join(cells) + f" | {H} |")
    return "\n".join(lines)


def plot(path, out: dict, maps: dict):
    """Coverage bars per plant (top) and the unsteady plant's convergence regions (bottom)."""
    from matplotlib.figure import Figure

    from highalpha_env.analysis.regions_plot import draw_mask, label_axes

    idx = {(c["model"], c["controller"], ",".join(c["slice"]), c["convention"]): c for c in out["cases"]}
    models, names = out["models"], out["controllers"]
    fig = Figure(figsize=(6.5 * max(len(models), 2), 10))
    axes = fig.subplots(2, max(len(models), 2), squeeze=False)
    series = [("convergence", "coverage", s, f"coverage {s.replace('beta', 'β')}") for s in SLICES] + \
             [("task", "attraction_fraction", s, f"task {s.replace('beta', 'β')}") for s in SLICES]
    x = np.arange(len(names))
    w = 0.8 / len(series)
    for ax, m in zip(axes[0], models):
        for j, (k, key, s, lab) in enumerate(series):
            v = [idx.get((m, c, s, k), {}).get(key, np.nan) for c in names]
            ax.bar(x + (j - (len(series) - 1) / 2) * w, v, w, label=lab, color=f"C{j}",
                   hatch="//" if k == "task" else None, alpha=0.85)
        ax.axhline(0.95, color="k", ls="--", lw=1, label="target 0.95 (MPC, convergence)")
        ax.set_xticks(x, names, rotation=20)
        ax.set_ylim(0, 1.3)
        ax.set_title(f"{m} plant, α0 = {out['alpha']:g}°")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7, ncol=3, loc="upper left")
    for ax, s in zip(axes[1], SLICES):
        if ("unsteady", s) not in maps:
            ax.set_visible(False)
            continue
        sl, ctrl, atts = maps[("unsteady", s)]
        draw_mask(ax, sl, ctrl, colors="k", linewidths=2.5)
        ax.plot([], [], "k-", lw=2.5, label="controllable")
        for c, att in atts.items():
            col = COLORS.get(c, "tab:gray")
            if att.any() and not att.all():
                draw_mask(ax, sl, att, colors=col, linewidths=1.6)
            cov = idx[("unsteady", c, s, "convergence")]["coverage"]
            ax.plot([], [], "-", color=col, lw=2, label=f"{c} (coverage {cov:.2f})")
        label_axes(ax, sl)
        ax.legend(fontsize=7, loc="upper right")
        ax.set_title(f"unsteady plant: convergence regions ({sl.grid} × {sl.grid}, developed sideslip)")
    fig.suptitle("Coverage of the open-loop controllable region (TV + aileron, saturated and rate-limited)")
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def main(argv=None) -> int:
    import torch

    torch.set_num_threads(1)  # small nets: threads cost more than they give on shared cores
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid", type=int, default=11,
                    help="lattice points per slice axis for every controller, >= 3 (default 11; the MPC solves "
                         "one QP per point and decision)")
    ap.add_argument("--alpha", type=float, default=40.0, metavar="DEG")
    ap.add_argument("--models", default="unsteady,nonlinear", help="comma-separated plants (default unsteady,nonlinear)")
    ap.add_argument("--controllers", default=DEFAULT_CONTROLLERS, help=f"comma-separated (default {DEFAULT_CONTROLLERS})")
    ap.add_argument("--json", default="out/coverage_vs_limit.json")
    ap.add_argument("--plot", default="out/coverage_vs_limit.png")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    if args.grid < 3:
        ap.error(f"--grid {args.grid} must be >= 3")
    models = [m.strip() for m in args.models.split(",") if m.strip()]
    names = [c.strip() for c in args.controllers.split(",") if c.strip()]
    t0 = time.perf_counter()
    try:
        out, maps = study(args.alpha, args.grid, models, names, progress=not args.no_progress)
    except (ValueError, FileNotFoundError) as e:
        ap.error(str(e))
    out["wall_s"] = round(time.perf_counter() - t0, 1)
    out["host"] = {"cpus": os.cpu_count(), "load_avg": list(os.getloadavg())}
    for p in (args.json, args.plot):
        Path(p).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
    plot(args.plot, out, maps)
    print(table(out))
    print(f"wrote {args.json}, {args.plot}  [{out['wall_s']:.0f} s]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
