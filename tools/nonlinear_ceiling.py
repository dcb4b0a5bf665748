"""The nonlinear plant's recoverable set by optimal control: START share and a (beta, p) slice.

    python tools/nonlinear_ceiling.py [--alpha 40] [--constraints envelope] [--draws 200]
        [--batch 0:50] [--T 10] [--knot 0.2] [--rays 4] [--ray-index 0,1] [--check-rays]
        [--check-draws 20] [--json out/nonlinear_ceiling.json]
    python tools/nonlinear_ceiling.py --merge out/a.json out/b.json ... [--slice-from R.json ...]
        [--convergence-from C.json ...] --json out/merged.json
    python tools/nonlinear_ceiling.py --table out/full.json out/no_k.json ... [--slice-from R.json ...]
        [--fly lqr,lqr-bryson,place] --json out/physics.json

The starts are the protocol's test set (agents.protocol.test_starts: the env's START
distribution, seed 2026, ``--draws`` of them), the same starts ``eval.py`` flies, so that the
ceiling's per-start mask gives each controller's success over the recoverable starts. Each start
is solved by highalpha_env.analysis.recoverable_nonlinear.NonlinearCeiling (CasADi + IPOPT,
direct multiple shooting; a start counts recoverable only when the production Stepper, flying the
plan, keeps the constraints and ends in the recovery box). ``--batch i:j`` solves starts i … j−1
only (long runs in pieces), ``--merge`` joins such pieces (same settings) into one JSON. The first
``--check-draws`` of a batch are solved again with half the knot spacing and with twice T (how the
answer moves with knots and horizon). The (β, p) slice: rays from trim in (β/β_lim, p/p_lim) of
the constraint set at ``--rays`` angles over the upper half plane (the model is odd in the state:
the lower half is the mirror), lag states and r, φ at 0, each bisected for its recoverable extent
(``--ray-index`` solves some of them, ``--batch i:i`` no START draws: a slice in pieces, joined
by ``--merge ... --slice-from``; ``--check-rays`` re-solves each ray's bracket at knot/2 and 2T).
``--physics`` switches a large-amplitude effect off (physics_variant); ``--table`` lays such runs
(the same starts) side by side, one row per constraint set and physics, with the extents of the
rays of ``--slice-from`` runs and, with ``--fly``, the given controllers flown from the whole test
set on each row's physics (what departs the controllers, beside what bounds the set). Writes JSON (default out/);
the committed copy is docs/results/nonlinear_ceiling.json.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from agents.protocol import TEST_SEED, test_starts  # noqa: E402
from highalpha_env.task import EPISODE_S  # noqa: E402
from highalpha_env.analysis.recoverable_nonlinear import (CONSTRAINT_SETS, PHYSICS_VARIANTS,  # noqa: E402
                                                          STATUSES, NonlinearCeiling, physics_variant,
                                                          ray_extent, start_share)

_SETTINGS = ("alpha_deg", "constraints", "physics", "T_s", "knot_s", "hold_s", "substeps", "margin", "draws_of",
             "test_seed")


def merge(paths) -> dict:
    """One JSON from batch JSONs of the same settings (start records concatenated by index)."""
    parts = [json.loads(Path(p).read_text()) for p in paths]
    base = parts[0]
    for p, d in zip(paths, parts):
        for k in _SETTINGS:
            if d.get(k) != base.get(k):
                raise ValueError(f"{p}: {k} = {d.get(k)!r}, but {paths[0]} has {base.get(k)!r}; "
                                 "merge only batches of one setting")
    parts.sort(key=lambda d: d["batch"][0])
    for a, b in zip(parts, parts[1:]):
        if a["batch"][1] != b["batch"][0]:
            raise ValueError(f"batches {a['batch']} and {b['batch']} leave a gap or overlap")
    out = {k: base[k] for k in _SETTINGS if k in base}
    out["limits"] = base["limits"]
    out["batch"] = [parts[0]["batch"][0], parts[-1]["batch"][1]]
    out["batch_commands"] = [c for d in parts for c in d.get("batch_commands", [d["command"]])]  # a merge's own pieces
    st = {"n": 0, "recoverable": 0, "status": {s: 0 for s in STATUSES}, "ipopt_status": {}, "certified_by": {},
          "plan": {}, "recoverable_mask": [], "answer": [], "violation": [], "reflown_worst_excess": None}
    for d in parts:
        s = d["start"]
        st["n"] += s["n"]
        st["recoverable"] += s["recoverable"]
        for key in ("status", "ipopt_status", "certified_by", "plan"):
            for k, v in s.get(key, {}).items():
                st[key][k] = st[key].get(k, 0) + v
        for key in ("recoverable_mask", "answer", "violation"):
            st[key] += s[key]
        if s["reflown_worst_excess"] is not None:
            st["reflown_worst_excess"] = max(st["reflown_worst_excess"] or -math.inf, s["reflown_worst_excess"])
    st["share"] = st["recoverable"] / st["n"]
    if all("cpu_seconds" in d["start"] for d in parts):  # CPU s of the START solves (not the checks)
        st["cpu_seconds"] = round(sum(d["start"]["cpu_seconds"] for d in parts), 1)
        st["cpu_seconds_per_start"] = round(st["cpu_seconds"] / st["n"], 1)
    out["start"] = st
    out["convergence"] = join_convergence([d.get("convergence", {}) for d in parts])
    for d in parts:
        if "slice_beta_p" in d:
            out["slice_beta_p"] = d["slice_beta_p"]
    out["seconds"] = round(sum(d["seconds"] for d in parts), 1)
    return out


def join_convergence(convs) -> dict:
    """The convergence checks of several runs as one (counts added per setting; count dicts such as
    ``status`` and ``plan`` added per key; ``cpu_seconds`` added)."""
    conv = {}
    for cv in convs:
        for name, c in cv.items():
            m = conv.setdefault(name, {"T_s": c["T_s"], "knot_s": c["knot_s"], "from": c.get("from", "cold")})
            if (m["T_s"], m["knot_s"], m["from"]) != (c["T_s"], c["knot_s"], c.get("from", "cold")):
                raise ValueError(f"convergence {name!r}: T_s, knot_s, from = {c['T_s']}, {c['knot_s']}, "
                                 f"{c.get('from', 'cold')} in one run, {m['T_s']}, {m['knot_s']}, {m['from']} in another")
            for k, v in c.items():
                if k in ("T_s", "knot_s", "from"):
                    continue
                if isinstance(v, dict):
                    d = m.setdefault(k, {})
                    for kk, vv in v.items():
                        d[kk] = d.get(kk, 0) + vv
                else:
                    m[k] = round(m.get(k, 0) + v, 1)
    return conv


#: the flat fields of a ray's boundary check (--check-rays; null where the ray was not checked)
RAY_CHECKS = {"knot2_at_extent": ("knot/2", "at_extent"), "knot2_at_not": ("knot/2", "at_not_recoverable"),
              "T2_at_extent": ("2T", "at_extent"), "T2_at_not": ("2T", "at_not_recoverable"),
              "both_at_extent": ("knot/2, 2T", "at_extent"), "both_at_not": ("knot/2, 2T", "at_not_recoverable"),
              "knot2_extent": ("knot/2", "extent")}


def join_slices(slices) -> dict:
    """The (beta, p) rays of several runs (pieces of one slice: same ray count and tolerance) as one.
    A ray solved in two pieces must have the same answer (the solves are deterministic); its
    records are joined. Each ray gets the flat fields of :data:`RAY_CHECKS`."""
    base = slices[0]
    for s in slices[1:]:
        if s["note"] != base["note"] or s.get("of_rays") != base.get("of_rays"):
            raise ValueError("slice pieces of different ray sets or tolerances: "
                             f"{base.get('of_rays')} rays, {base['note']!r} vs {s.get('of_rays')}, {s['note']!r}")
    rays = {}
    for r in (r for s in slices for r in s["rays"]):
        old = rays.get(r["angle_deg"])
        if old is not None and (old["extent"], old.get("not_recoverable_at")) != (r["extent"], r.get("not_recoverable_at")):
            raise ValueError(f"ray {r['angle_deg']:g} deg solved twice with different answers: extent "
                             f"{old['extent']} vs {r['extent']}")
        rays[r["angle_deg"]] = {**(old or {}), **r} if old is None or "convergence" in r else {**r, **old}
    for r in rays.values():
        for flat, (name, key) in RAY_CHECKS.items():
            r[flat] = r.get("convergence", {}).get(name, {}).get(key)
    return {**base, "rays": [rays[k] for k in sorted(rays)]}


_SAME_STARTS = ("alpha_deg", "T_s", "knot_s", "draws_of", "test_seed", "batch")


def table(paths, slice_paths=(), fly_names=()) -> dict:
    """One row per (constraint set, physics) from result JSONs of the same starts and T (or the
    rows of an earlier ``--table`` JSON of them; a later JSON may solve fewer of the same first
    starts, its row's ``n`` says how many), with the extents of the (beta, p) rays of
    ``slice_paths`` (runs with ``--rays`` matched to a row by constraint set and physics; null where
    none was solved; a setting with rays but no START run gets a row of nulls for START) and, per row's physics, the flights of the controllers ``fly_names`` on the
    whole test set (:func:`fly_variant`)."""
    parts = [json.loads(Path(p).read_text()) for p in paths]
    base = parts[0]
    rows = {}
    for p, d in zip(paths, parts):
        for k in _SAME_STARTS[:-1]:
            if d.get(k) != base.get(k):
                raise ValueError(f"{p}: {k} = {d.get(k)!r}, but {paths[0]} has {base.get(k)!r}; "
                                 "a table compares the same starts under the same settings")
        if d["batch"][0] != base["batch"][0] or d["batch"][1] > base["batch"][1]:
            raise ValueError(f"{p}: starts {d['batch']}, but {paths[0]} has {base['batch']}; a row may solve "
                             "fewer of the same first starts (its n says how many), not others")
        if "rows" in d:  # an earlier table of the same starts: its rows as they were
            rows.update({k: {f: v for f, v in r.items() if not f.startswith("ray_") and f != "flights"}
                         for k, r in d["rows"].items()})
            continue
        s = d["start"]
        rows[f"{d['constraints']}, {d.get('physics', 'full')}"] = {"constraints": d["constraints"],
                                                                 "physics": d.get("physics", "full"),
                                                                 "recoverable": s["recoverable"], "n": s["n"], "share": s["share"],
                                          **{k: v for k, v in s["status"].items()}, "source_command": d["command"]}
    extents, slice_commands = {}, []
    for p in slice_paths:
        d = json.loads(Path(p).read_text())
        if "slice_beta_p" not in d or d["alpha_deg"] != base["alpha_deg"]:
            raise ValueError(f"{p}: no (beta, p) rays at alpha = {base['alpha_deg']} deg (run with --rays)")
        key = f"{d['constraints']}, {d.get('physics', 'full')}"
        if key not in rows:  # rays of a setting whose START draws were not solved: a row of rays only
            rows[key] = {"constraints": d["constraints"], "physics": d.get("physics", "full"), "recoverable": None,
                         "n": None, "share": None, **{k: None for k in STATUSES}, "source_command": None}
        for r in d["slice_beta_p"]["rays"]:
            extents.setdefault(key, {})[f"ray_{r['angle_deg']:g}"] = r["extent"]
        slice_commands.append(d["command"])
    names = sorted({k for e in extents.values() for k in e}, key=lambda k: float(k[4:]))
    flights = {ph: fly_variant(base["alpha_deg"], ph, fly_names, base["draws_of"], base["test_seed"])
               for ph in dict.fromkeys(r["physics"] for r in rows.values())} if fly_names else {}
    for key, r in rows.items():
        r.update({n: extents.get(key, {}).get(n) for n in names})
        if flights:
            r["flights"] = flights[r["physics"]]
    out = {k: base[k] for k in _SAME_STARTS} | {"rows": rows, "rays": names, "slice_commands": slice_commands,
                                                "seconds": round(sum(d["seconds"] for d in parts), 1)}
    if fly_names:
        out["k_speedup"] = k_speedup(base["alpha_deg"])
        out["flights_note"] = (f"each controller designed as eval.py does (on the row's plant, whose linearisation at "
                               f"beta = 0 is the full model's) flown {EPISODE_S:g} s from all {base['draws_of']} test "
                               "starts (START, seed "
                               f"{base['test_seed']}) on the row's physics, departing at the env's departure limits")
    return out


#: the ΔC at which the aircraft file calibrates the C_l lag's k3 tables ("50 % faster at ΔC = 0.02")
K3_CALIBRATION_DC = 0.02


def k_speedup(alpha_deg, betas_deg=(8.0, 10.0, 14.4, 18.0)) -> dict:
    """How much faster the k terms make the C_l vortex lag: dC_l,d/dt of the full model over that
    with the k terms off (``no_k``), at r = p = φ = 0, for a lag ΔC = K3_CALIBRATION_DC short of its
    static value (the calibration point) and for a sudden sideslip (the lag at 0, ΔC = its whole
    static value), per |β| (deg). The ratio is 1 + k3 w(β) τ ΔC² for eq. (6)'s cubic term alone."""
    from highalpha_env.dynamics import LateralDynamics

    full = LateralDynamics(None, "nonlinear", alpha_deg)
    nok = LateralDynamics(None, physics_variant("no_k"), alpha_deg)
    i = full.state_names.index("Cl_d")
    g = full._nl[[lag.coefficient for lag in full._nl].index("Cl")]
    rows = []
    for b in betas_deg:
        st = float(g.static_delta(math.radians(b)))
        row = {"beta_deg": b, "static_delta_C": st}
        for name, dC in (("at_calibration", K3_CALIBRATION_DC), ("at_sudden_sideslip", st)):
            x = np.zeros((1, full.n))
            x[0, 0], x[0, i] = math.radians(b), st - dC
            u = np.zeros((1, 2))
            row[name] = float(full.rhs(x, u)[0, i] / nok.rhs(x, u)[0, i])
        rows.append(row)
    return {"alpha_deg": alpha_deg, "calibration_dC": K3_CALIBRATION_DC, "rows": rows}


def fly_variant(alpha_deg, physics, names, draws, seed) -> dict:
    """The controllers ``names`` flown from the ``draws`` test starts on the nonlinear plant with
    ``physics`` (``"full"`` or a :data:`PHYSICS_VARIANTS` name): per controller the success and
    departure rates, the median departure time (s, of the departed rows) and which limit each
    departure crossed first (the rigid state farthest past its limit, in units of the limit)."""
    from agents.protocol import build
    from highalpha_env.env import DEPARTURE_RAD
    from highalpha_env.rollout import fly, make_core

    aero = None if physics == "full" else physics_variant(physics)
    core = make_core("nonlinear", alpha_deg, aero=aero)
    x0 = test_starts(core, draws, seed)
    out = {}
    for n in names:
        f = fly(build(n, core), core, x0, EPISODE_S)
        dep = f.departed
        over = np.abs(f.final_state[dep, :4]) / DEPARTURE_RAD
        first = np.array(["beta", "p", "r", "phi"])[over.argmax(axis=1)] if dep.any() else np.array([])
        out[n] = {"success_rate": float(f.success.mean()), "departure_rate": float(dep.mean()),
                  "median_departure_s": float(np.median(f.departure_time_s[dep])) if dep.any() else None,
                  "departed_by": {k: int((first == k).sum()) for k in ("beta", "p", "r", "phi")}}
        print(f"{physics:>13} {n:>10}: success {out[n]['success_rate']:.3f}, departed {out[n]['departure_rate']:.3f} "
              f"(median at {out[n]['median_departure_s']} s; first past {out[n]['departed_by']})")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alpha", type=float, default=40.0)
    ap.add_argument("--constraints", choices=CONSTRAINT_SETS, default="envelope")
    ap.add_argument("--physics", choices=("full",) + tuple(PHYSICS_VARIANTS), default="full",
                    help="switch one large-amplitude effect off (physics_variant)")
    ap.add_argument("--draws", type=int, default=200, help="size of the protocol's test set (seed 2026)")
    ap.add_argument("--batch", default=None, help="i:j, solve starts i … j-1 only (default all)")
    ap.add_argument("--T", type=float, default=10.0, help="s by which the recovery box is reached")
    ap.add_argument("--knot", type=float, default=0.2, help="knot spacing, s (a whole number of env steps)")
    ap.add_argument("--rays", type=int, default=0, help="rays of the (beta, p) slice (0: none)")
    ap.add_argument("--ray-tol", type=float, default=0.02, help="bisection bracket, fraction of the edge")
    ap.add_argument("--ray-index", default=None,
                    help="comma-separated indices of the --rays angles to solve (default all; a slice in pieces)")
    ap.add_argument("--check-rays", action="store_true",
                    help="re-solve each ray's boundary bracket (last recoverable, first not) at knot/2 and at 2T")
    ap.add_argument("--check-draws", type=int, default=0,
                    help="draws of the batch re-solved at knot/2, at 2T and at both")
    ap.add_argument("--check-from", choices=("carried", "cold"), default="carried",
                    help="the re-solves start from the base setting's certified plans carried onto the refined "
                         "knots (warm start and a flight to certify; default), or cold from the guesses")
    ap.add_argument("--rebisect", action="store_true",
                    help="with --check-rays: bisect each ray again with knot/2 above its extent (the extent's move)")
    ap.add_argument("--merge", nargs="+", default=None, help="batch JSONs to join (nothing is solved)")
    ap.add_argument("--slice-from", nargs="+", default=None,
                    help="with --merge: take the (beta, p) rays from these JSONs (pieces of one slice)")
    ap.add_argument("--convergence-from", nargs="+", default=None,
                    help="with --merge: take the convergence check from these JSONs (their counts added)")
    ap.add_argument("--table", nargs="+", default=None,
                    help="runs of several --physics to lay side by side (or an earlier --table JSON of them)")
    ap.add_argument("--fly", default="",
                    help="with --table: comma-separated controllers flown on each row's physics from all test starts")
    ap.add_argument("--json", default="out/nonlinear_ceiling.json")
    a = ap.parse_args(argv)
    cmd = "python tools/nonlinear_ceiling.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if a.table:
        out = {"command": cmd, **table(a.table, a.slice_from or (),
                                       [n.strip() for n in a.fly.split(",") if n.strip()])}
        p = Path(a.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(out, indent=1))
        for k, r in out["rows"].items():
            print(f"{k:>24}: {r['recoverable']} of {r['n']}; " + ", ".join(f"{n} {r[n]}" for n in out["rays"]))
        return
    if a.merge:
        out = {"command": cmd, **merge(a.merge)}
        for files, key in ((a.slice_from, "slice_beta_p"), (a.convergence_from, "convergence")):
            got = []
            for f in files or ():
                d = json.loads(Path(f).read_text())
                for k in ("alpha_deg", "constraints", "physics", "T_s", "knot_s", "draws_of", "test_seed"):
                    if d.get(k) != out.get(k):
                        raise ValueError(f"{f}: {k} = {d.get(k)!r}, the merged batches have {out.get(k)!r}")
                if key not in d:
                    raise ValueError(f"{f} has no {key!r} (run with --rays / --check-draws)")
                got.append(d[key])
                out["batch_commands"].append(d["command"])
                out["seconds"] = round(out["seconds"] + d["seconds"], 1)
            if got:
                out[key] = join_slices(got) if key == "slice_beta_p" else join_convergence(got)
    else:
        out = {"command": cmd, **solve(a)}
    p = Path(a.json)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(out, indent=1))
    s = out["start"]
    print(f"START: {s['recoverable']} of {s['n']} recoverable ({s['share']:.3f}); {s['status']}")
    print(f"wrote {p} [{out['seconds']} s]")


def CHECKS(T, knot) -> dict:
    """The refined transcriptions a result is checked against: name → (T s, knot s)."""
    return {"knot/2": (T, knot / 2), "2T": (2 * T, knot), "knot/2, 2T": (2 * T, knot / 2)}


def solve(a) -> dict:
    t0 = time.time()
    aero = None if a.physics == "full" else physics_variant(a.physics)
    c = NonlinearCeiling(a.alpha, a.constraints, a.T, a.knot, aero=aero)
    starts = test_starts(c.dyn, a.draws)
    i, j = (0, a.draws) if a.batch is None else (int(v) for v in a.batch.split(":"))
    if not (0 <= i <= j <= a.draws) or (i == j and not a.rays):
        raise ValueError(f"--batch {a.batch}: need 0 <= i < j <= --draws ({a.draws}) "
                         "(i = j, no START draws, only with --rays)")
    starts = starts[i:j]
    answers = []
    c0 = time.process_time()
    out = {"alpha_deg": a.alpha, "constraints": a.constraints, "physics": a.physics, "limits": c.limits,
           "T_s": a.T, "knot_s": a.knot, "hold_s": (c.K - c.k_box) * c.h, "substeps": c.substeps,
           "margin": list(c.margin), "draws_of": a.draws, "test_seed": TEST_SEED, "batch": [i, j],
           "start": start_share(c, starts, answers=answers)}
    out["start"]["cpu_seconds"] = round(time.process_time() - c0, 1)
    m = min(a.check_draws, len(starts))
    conv = {}
    for name, (T, h) in CHECKS(a.T, a.knot).items():
        if m == 0:
            break
        c0 = time.process_time()
        cc = NonlinearCeiling(a.alpha, a.constraints, T, h, aero=aero)
        carry = a.check_from == "carried"
        # a longer T: the carried flight first (it already holds the box by the shorter T); finer
        # knots: IPOPT first (the carried flight is the same flight, so IPOPT is what is measured)
        first = T != a.T
        r = start_share(cc, starts[:m], from_answers=answers[:m] if carry else None, from_knot_s=a.knot,
                        carried_first=first)
        base = out["start"]["recoverable_mask"][:m]
        conv[name] = {"T_s": T, "knot_s": h, "from": a.check_from + (" (flown first)" if carry and first else ""),
                      "draws": m, "recoverable": r["recoverable"],
                      "base_recoverable": int(sum(base)),
                      "changed": int(sum(x != y for x, y in zip(r["recoverable_mask"], base))),
                      "lost": int(sum(y and not x for x, y in zip(r["recoverable_mask"], base))),
                      "status": r["status"], "plan": {"solved": 0, "carried": 0, **r["plan"]},
                      "certified_by": r["certified_by"], "cpu_seconds": round(time.process_time() - c0, 1)}
        print(f"{name}: {r['recoverable']} of {m} (base setting: {conv[name]['base_recoverable']}; "
              f"plans {conv[name]['plan']}, {conv[name]['cpu_seconds']} s CPU)")
    out["convergence"] = conv
    if a.rays:
        lim = np.array([c.limits["beta"], c.limits["p"]])
        angles = np.linspace(0.0, math.pi, a.rays, endpoint=False)
        idx = range(a.rays) if a.ray_index is None else [int(v) for v in a.ray_index.split(",")]
        if any(not 0 <= k < a.rays for k in idx):
            raise ValueError(f"--ray-index {a.ray_index}: indices of the {a.rays} rays are 0 … {a.rays - 1}")
        check = CHECKS(a.T, a.knot) if a.check_rays else {}
        checkers = {name: NonlinearCeiling(a.alpha, a.constraints, T, h, aero=aero) for name, (T, h) in check.items()}
        rays = []
        for k in idx:
            ang = angles[k]
            d = np.zeros(c.n)
            d[0], d[1] = lim[0] * math.cos(ang), lim[1] * math.sin(ang)
            w0, c0 = time.time(), time.process_time()
            s, hi, solves = ray_extent(c, d, 1.0, tol=a.ray_tol, bracket=True)
            plan = c._warm if s > 0 else None  # the plan certified at the extent (the bisection's last)
            ray = {"angle_deg": math.degrees(ang), "extent": s, "beta_deg": math.degrees(s * d[0]),
                   "p_dps": math.degrees(s * d[1]), "not_recoverable_at": hi, "solves": solves,
                   "seconds": round(time.time() - w0, 1), "cpu_seconds": round(time.process_time() - c0, 1)}
            print(f"ray {math.degrees(ang):5.1f} deg: extent {s:.3f} of the limits (first not: {hi}), "
                  f"{solves} solves, {ray['seconds']} s")
            if checkers and hi is not None:  # does the bracket hold with finer knots / longer T?
                ray["convergence"] = {}
                for name, cc in checkers.items():
                    c0 = time.process_time()
                    w = cc.carry(*plan, c.h) if plan is not None else None
                    first = cc.T != c.T  # as for the START draws
                    at_s = cc.solve(s * d, warm=w, carried=w, carried_first=first) if s > 0 else None
                    # the bracket's far end: warm from the extent's plan (a neighbouring start)
                    w2 = cc.carry(at_s.states, at_s.deflections, cc.h) if at_s is not None and at_s.recoverable else w
                    at_hi = cc.solve(hi * d, warm=w2, carried=w2)
                    e = {"T_s": cc.T, "knot_s": cc.h, "at_extent": None if at_s is None else at_s.recoverable,
                         "at_not_recoverable": at_hi.recoverable}
                    if name == "knot/2" and a.rebisect and at_s is not None and at_s.recoverable:
                        # the extent with finer knots: bisection above the coarse extent
                        lo2 = hi if at_hi.recoverable else s
                        wl = (at_hi if at_hi.recoverable else at_s)
                        s2, hi2, n2 = ray_extent(cc, d, 1.0, tol=a.ray_tol, bracket=True, lo=lo2,
                                                 warm=(wl.states, wl.deflections))
                        e.update({"extent": s2, "not_recoverable_at": hi2, "solves": n2 + 2,
                                  "extent_moved": s2 - s})
                    e["cpu_seconds"] = round(time.process_time() - c0, 1)
                    ray["convergence"][name] = e
                print(f"  bracket re-solved: {ray['convergence']}")
            rays.append(ray)
        out["slice_beta_p"] = {"note": "rays from trim in (beta/beta_lim, p/p_lim), r = phi = 0, lag states 0; "
                               f"extent 1 = the constraint set's edge; bisection to {a.ray_tol:g} of the edge (extent: the "
                               "largest recoverable probe)", "of_rays": a.rays,
                               "rays": rays}
    out["seconds"] = round(time.time() - t0, 1)
    return out


if __name__ == "__main__":
    main()
