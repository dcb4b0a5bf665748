"""NMPC on the nonlinear plant: one decision's time, and START success against lqr-bryson and the ceiling.

    python benchmarks/nmpc_speed.py [--alpha 40] [--draws 15] [--batch A:B] [--variant ceiling]
                                    [--observe full,measured-nl,measured] [--horizon 3] [--raw]
                                    [--json out/nmpc.json]
    python benchmarks/nmpc_speed.py --merge out/a.json out/b.json --json docs/results/nmpc.json

Flies ``lqr-bryson`` and the NMPC from starts ``A..B-1`` of the protocol's test set
(agents.protocol.test_starts: START distribution, seed 2026; default the first ``--draws``) on the
nonlinear plant for the full episode, once per information pattern of ``--observe`` (default
``full,measured-nl``): ``full`` (the env's ``observe="full"``: the true state, lag states
included, the ceiling's information), ``measured-nl`` (the default observation; the NMPC's
nonlinear-model observer, ``estimator="nonlinear"``) and ``measured`` (the same observation,
lqr-bryson's linear Kalman estimator). ``--variant ceiling`` (default) is the registry's
``nmpc-ceiling`` (agents.nmpc.ceiling_nmpc: the first decision is the nonlinear ceiling's plan,
NonlinearCeiling.solve, re-solved with the NMPC's ``plan_margin``, then real-time iterations
tracking it; ``--horizon`` its horizon, s); ``plain`` is ``nmpc`` (tracking to trim). The
information patterns share one ceiling: a start's first-decision plans are solved once (the
measured patterns' first estimate equals the true state, lag states 0 as START draws them), and
each pattern's first decision is charged the ceiling's time as if it had solved them itself.

Prints JSON: per pattern success and departure counts, the departure times, and the decision
times (s: wall time of one decision on this machine, load not controlled): count, median, 90th
percentile and worst of all decisions, of the first decisions (the ceiling's solves, seconds to
minutes) and of the later ones, and a histogram (``decision_hist_ms``); the nonlinear ceiling of
the same starts read from docs/results/nonlinear_ceiling.json; ``targets`` puts each figure
beside its target (median decision ≤ 20 ms; START success ≥ 0.9 × the ceiling's share on those
starts). ``--raw`` also keeps every decision's time; ``--merge`` joins the ``--raw`` JSONs of
consecutive batches (counts summed, masks and times concatenated, the statistics of the joined
times; each batch's command kept) and writes them without the per-decision times, so that each
run stays short and the committed JSON small.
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

from agents.nmpc import NMPCPolicy, ceiling_nmpc  # noqa: E402
from agents.protocol import TEST_SEED, test_starts  # noqa: E402
from agents.registry import make_controller  # noqa: E402
from highalpha_env.rollout import fly, make_core  # noqa: E402

#: information pattern -> (the env's observe option, NMPCPolicy's estimator)
PATTERNS = {"full": ("full", "kalman"), "measured": ("measured", "kalman"), "measured-nl": ("measured", "nonlinear")}
TARGET_MEDIAN_S, TARGET_RATIO = 0.020, 0.9


class SharedCeiling:
    """A NonlinearCeiling whose answers are kept per start (x0, d0) and problem (its margins, guesses,
    warm start): the information patterns fly the same starts, and the ceiling's first-decision
    plans need be solved once per start. ``seconds`` sums a start's solves; ``margin`` and
    ``guesses`` are the ceiling's own (NMPCPolicy changes them for its plan with margins)."""

    def __init__(self, alpha, T, h):
        from highalpha_env.analysis.recoverable_nonlinear import NonlinearCeiling
        self.c = NonlinearCeiling(alpha, "envelope", T=T, knot_s=h)
        self.T, self.h, self.K = self.c.T, self.c.h, self.c.K
        self.memo, self.seconds, self.first_by, self.observe = {}, {}, {}, None

    margin = property(lambda self: self.c.margin, lambda self, v: setattr(self.c, "margin", v))
    guesses = property(lambda self: self.c.guesses, lambda self, v: setattr(self.c, "guesses", v))

    def solve(self, x0, d0, warm=None):
        start = np.asarray(np.r_[x0, d0], float).tobytes()
        key = (start, tuple(self.c.margin), tuple(self.c.guesses), warm is None)
        if key not in self.memo:
            t0 = time.perf_counter()
            self.memo[key] = self.c.solve(x0, d0, warm=warm)
            self.seconds[start] = self.seconds.get(start, 0.0) + time.perf_counter() - t0
            self.first_by.setdefault(start, self.observe)
        return self.memo[key]


#: decision-time histogram bin edges, ms (the last bin open)
HIST_EDGES_MS = (0.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1e3, 1e4, 1e5)


def _hist(ts):
    """Counts of decision times (s) per bin of :data:`HIST_EDGES_MS` (the last bin open above)."""
    edges = np.r_[HIST_EDGES_MS, np.inf]
    return np.histogram(1e3 * np.asarray(ts, float), bins=edges)[0].astype(int).tolist()


def _times(ts):
    ts = np.asarray(ts, float)
    if not len(ts):
        return {"n": 0}
    return {"n": int(len(ts)), "median_s": float(np.median(ts)), "p90_s": float(np.percentile(ts, 90)),
            "worst_s": float(ts.max())}


def _finite(v):
    return [None if not math.isfinite(t) else round(float(t), 2) for t in v]


def fly_pattern(core, x0, a, ceiling, estimator="kalman", tag=None):
    """One information pattern's flights: its JSON record and the per-decision times."""
    kw = {"horizon_s": a.horizon} if a.horizon is not None else {}
    kw["estimator"] = estimator
    pol = ceiling_nmpc(core, ceiling=ceiling, **kw) if a.variant == "ceiling" else NMPCPolicy(core, **kw)
    t0 = time.perf_counter()
    if ceiling is not None:
        ceiling.observe = tag
    fl = fly(pol, core, x0)
    ts = np.array(pol.stats["solve_s"])
    first = np.zeros(len(ts), bool)
    first[:len(x0)] = True  # every row decides at t = 0 first, row by row
    ft = ts[first].copy()
    if ceiling is not None:  # a plan another pattern solved: count the ceiling's own time, as if solved here
        for i, x in enumerate(x0):
            ft[i] += ceiling.seconds.get(np.asarray(np.r_[x, 0.0, 0.0], float).tobytes(), 0.0) \
                if ceiling.first_by.get(np.asarray(np.r_[x, 0.0, 0.0], float).tobytes()) != tag else 0.0
    ts = np.r_[ft, ts[~first]]
    first = np.zeros(len(ts), bool)
    first[:len(x0)] = True
    rec = {"success": int(fl.success.sum()), "departed": int(fl.departed.sum()),
           "success_mask": fl.success.tolist(), "departure_time_s": _finite(fl.departure_time_s),
           "recovery_time_s": _finite(fl.recovery_time_s),
           "decision_s": _times(ts), "first_decision_s": _times(ts[first]), "later_decision_s": _times(ts[~first]),
           "later_decision_times_s": [round(float(t), 5) for t in ts[~first]],
           "first_decision_times_s": [round(float(t), 3) for t in ts[first]],
           "first_plan": list(pol.stats["ceiling"]), "plan_margin": list(pol.stats["plan_margin"]),
           "rti": pol.stats["rti"], "full_solves": pol.stats["full_solves"], "resolves": pol.stats["resolves"],
           "ipopt_not_converged": pol.stats["not_converged"], "failed": pol.stats["failed"],
           "horizon_s": pol.horizon_s, "knots": pol.K, "flight_wall_s": round(time.perf_counter() - t0, 1)}
    return rec


def targets(out):
    """``targets`` of a (merged) record: median decision and START success vs the ceiling."""
    cs = out.get("ceiling_mask")
    t = {}
    for ob in out["observe"]:
        r = out["nmpc"][ob]
        later = np.array(r["later_decision_times_s"])
        allt = np.r_[later, r["first_decision_times_s"]]
        t[ob] = {"decision_median_s": {"value": float(np.median(allt)), "later_only": float(np.median(later)),
                                       "target": TARGET_MEDIAN_S,
                                       "ratio": float(np.median(allt)) / TARGET_MEDIAN_S}}
        if cs is not None:
            rec = np.array(cs, bool)
            ok = np.array(r["success_mask"], bool)[:len(rec)]
            share = float(rec.mean())
            t[ob]["start_success_vs_ceiling"] = {"draws": int(len(rec)), "ceiling_recoverable": int(rec.sum()),
                                                 "nmpc_success": int(ok.sum()),
                                                 "ratio": float(ok.mean()) / share if share > 0 else None,
                                                 "target": TARGET_RATIO}
            t[ob]["success_of_recoverable"] = float(ok[rec].mean()) if rec.any() else None
    if cs is not None:
        rec = np.array(cs, bool)
        base = np.array(out["lqr-bryson"]["success_mask"], bool)[:len(rec)]
        t["lqr_bryson_success_of_recoverable"] = float(base[rec].mean()) if rec.any() else None
    return t


def rows(out):
    """One table row per information pattern (docs/results/tables.toml ``nmpc_a40``)."""
    rs = []
    for ob in out["observe"]:
        r, t = out["nmpc"][ob], out["targets"][ob]
        dep = [v for v in r["departure_time_s"] if v is not None]
        sv = t.get("start_success_vs_ceiling", {})
        rs.append({"pattern": ob, "draws": len(r["success_mask"]), "success": r["success"],
                   "ceiling_recoverable": sv.get("ceiling_recoverable"), "ratio": sv.get("ratio"),
                   "lqr_bryson_success": out["lqr-bryson"]["success"],
                   "departure_median_s": float(np.median(dep)) if dep else None,
                   "decision_median_ms": 1e3 * r["decision_s"]["median_s"],
                   "decision_p90_ms": 1e3 * r["decision_s"]["p90_s"],
                   "later_worst_s": r["later_decision_s"].get("worst_s"),
                   "first_median_s": r["first_decision_s"].get("median_s"),
                   "first_worst_s": r["first_decision_s"].get("worst_s"),
                   "resolves": r["resolves"], "decisions": r["decision_s"]["n"]})
    return rs


def merge(paths):
    """Join batch JSONs (consecutive batches of the same settings) into one record."""
    parts = [json.loads(Path(p).read_text()) for p in paths]
    parts.sort(key=lambda j: j["batch"][0])
    out = {k: parts[0][k] for k in ("alpha_deg", "model", "test_seed", "variant", "observe", "horizon_s",
                                    "ceiling_start")}
    for prev, nxt in zip(parts, parts[1:]):
        if prev["batch"][1] != nxt["batch"][0]:
            raise ValueError(f"batches {prev['batch']} and {nxt['batch']} are not consecutive")
        for k in ("alpha_deg", "variant", "observe", "horizon_s"):
            if prev[k] != nxt[k]:
                raise ValueError(f"batches differ in {k}: {prev[k]!r} vs {nxt[k]!r}")
    out["batch"] = [parts[0]["batch"][0], parts[-1]["batch"][1]]
    out["draws"] = out["batch"][1] - out["batch"][0]
    out["batch_commands"] = [j["command"] for j in parts]
    b = {"success": 0, "departed": 0, "success_mask": []}
    for j in parts:
        for k in ("success", "departed"):
            b[k] += j["lqr-bryson"][k]
        b["success_mask"] += j["lqr-bryson"]["success_mask"]
    out["lqr-bryson"] = b
    out["nmpc"] = {}
    for ob in out["observe"]:
        rs = [j["nmpc"][ob] for j in parts]
        r = {k: sum(x[k] for x in rs) for k in ("success", "departed", "rti", "full_solves", "resolves",
                                                "ipopt_not_converged", "failed")}
        missing = [p for p, x in zip(paths, rs) if "later_decision_times_s" not in x]
        if missing:
            raise ValueError(f"{', '.join(map(str, missing))}: no per-decision times (run the batches with --raw)")
        for k in ("success_mask", "departure_time_s", "recovery_time_s", "later_decision_times_s",
                  "first_decision_times_s", "first_plan", "plan_margin"):
            r[k] = sum((x[k] for x in rs), [])
        later, first = np.array(r["later_decision_times_s"]), np.array(r["first_decision_times_s"])
        r["decision_s"] = _times(np.r_[first, later])
        r["first_decision_s"], r["later_decision_s"] = _times(first), _times(later)
        r["horizon_s"], r["knots"] = rs[0]["horizon_s"], rs[0]["knots"]
        r["flight_wall_s"] = round(sum(x["flight_wall_s"] for x in rs), 1)
        out["nmpc"][ob] = r
    if all(j.get("ceiling_mask") is not None for j in parts):
        out["ceiling_mask"] = sum((j["ceiling_mask"] for j in parts), [])
    out["targets"] = targets(out)
    out["rows"] = rows(out)
    return out


def slim(out):
    """The record without the per-decision times (they stay in ``--raw`` batch files): per pattern
    the decision-time histogram (``decision_hist_ms``: edges, counts of all and of the later
    decisions) beside the summary statistics."""
    for r in out["nmpc"].values():
        later, first = r.pop("later_decision_times_s"), r.pop("first_decision_times_s")
        r["decision_hist_ms"] = {"edges": list(HIST_EDGES_MS), "all": _hist(np.r_[first, later]),
                                 "later": _hist(later)}
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--alpha", type=float, default=40.0)
    ap.add_argument("--draws", type=int, default=15, help="first draws of the protocol's test set")
    ap.add_argument("--batch", default=None, help="A:B, starts A..B-1 of the test set instead of --draws")
    ap.add_argument("--variant", choices=("ceiling", "plain"), default="ceiling",
                    help="nmpc-ceiling (the ceiling's plan first, default) or nmpc (tracking to trim)")
    ap.add_argument("--observe", default="full,measured-nl",
                    help="information patterns, comma-separated: full, measured (Kalman), measured-nl (nonlinear observer)")
    ap.add_argument("--horizon", type=float, default=None, help="NMPC horizon, s (default the variant's)")
    ap.add_argument("--merge", nargs="+", default=None, help="batch JSONs to join (nothing is flown)")
    ap.add_argument("--json", default=None, help="also write the JSON here")
    ap.add_argument("--raw", action="store_true",
                    help="keep every decision's time in the JSON (what --merge needs of each batch)")
    a = ap.parse_args(argv)
    cmd = "python benchmarks/nmpc_speed.py " + " ".join(argv if argv is not None else sys.argv[1:])
    if a.merge:
        out = {"command": cmd, **merge(a.merge)}
        a.raw = False  # the joined record keeps the statistics, not every decision
    else:
        obs = [s.strip() for s in a.observe.split(",") if s.strip()]
        bad = [s for s in obs if s not in PATTERNS]
        if bad or not obs:
            raise SystemExit(f"--observe {a.observe!r}: allowed {', '.join(PATTERNS)} (comma-separated)")
        core = make_core("nonlinear", a.alpha)
        full = test_starts(core)
        if a.batch:
            try:
                i0, i1 = (int(v) for v in a.batch.split(":"))
            except ValueError:
                raise SystemExit(f"--batch {a.batch!r}: expected A:B (start indices of the test set)") from None
        else:
            i0, i1 = 0, a.draws
        if not 0 <= i0 < i1 <= len(full):
            raise SystemExit(f"--batch {i0}:{i1} must lie within the test set's {len(full)} starts")
        x0 = full[i0:i1]
        out = {"command": cmd, "alpha_deg": a.alpha, "model": "nonlinear", "batch": [i0, i1], "draws": i1 - i0,
               "test_seed": TEST_SEED, "variant": a.variant, "observe": obs, "horizon_s": a.horizon}
        base = fly(make_controller("lqr-bryson", core), core, x0)
        out["lqr-bryson"] = {"success": int(base.success.sum()), "departed": int(base.departed.sum()),
                             "success_mask": base.success.tolist()}
        from agents.nmpc import CEILING_OPTIONS
        shared = (SharedCeiling(a.alpha, 10.0, CEILING_OPTIONS["coarse_s"]) if a.variant == "ceiling" else None)
        out["nmpc"] = {}
        for ob in obs:
            c = make_core("nonlinear", a.alpha, observe=PATTERNS[ob][0])
            out["nmpc"][ob] = fly_pattern(c, x0, a, shared, PATTERNS[ob][1], ob)
        from highalpha_env.analysis.recoverable_nonlinear import cached_ceiling
        ceiling, start = cached_ceiling(core.dyn, full)
        ceiling.pop("slice_beta_p", None)
        out["ceiling_start"] = ceiling
        if start is not None and i1 <= ceiling["starts_solved"]:
            out["ceiling_mask"] = start[i0:i1].tolist()
        out["targets"] = targets(out)
        out["rows"] = rows(out)
    if not a.raw:
        out = slim(out)
    text = json.dumps(out, indent=1)
    print(text)
    if a.json:
        p = Path(a.json)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


if __name__ == "__main__":
    main()
