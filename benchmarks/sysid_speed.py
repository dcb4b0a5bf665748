"""Wall time of ``highalpha sysid explain`` on 24 forced-oscillation runs × 700 samples.

    python benchmarks/sysid_speed.py [--json] [--samples 700] [--repeats 3]

The data are the README tutorial's: delta65 truth with a C_l lag above α0 = 30° (hidden
``Cl:lag>=30``), roll and yaw oscillations at k = 0.025, 0.05, 0.075, 10° amplitude,
α0 = 25, 30, 35, 40° (24 runs), white noise. ``explain_s`` is the best of ``--repeats``
calls of :func:`highalpha_env.sysid.diagnose.explain` from ``static,rotary`` (the machine is
shared), a fresh fitter each time; ``load_s`` the CSV check and load; ``fit_s`` one fit of the
final model; ``diagnose_s`` one full diagnosis with evidence. Target: explain ≤ 5 s.
Not a test: wall time depends on the machine.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
import warnings
from pathlib import Path

from highalpha_env.sysid.data import load_csv
from highalpha_env.sysid.diagnose import diagnose, explain
from highalpha_env.sysid.fit import fit
from highalpha_env.sysid.synth import synthesize

TARGET_EXPLAIN_S = 5.0


def timed(fn):
    t = time.perf_counter()
    out = fn()
    return time.perf_counter() - t, out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--samples", type=int, default=700)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.csv"
        runs, _ = synthesize(path, hidden="Cl:lag>=30", samples=args.samples, seed=0)
        load_s, meas = timed(lambda: load_csv(path))
        best, ex = None, None
        for _ in range(args.repeats):
            s, ex = timed(lambda: explain(meas, "static,rotary"))
            best = s if best is None else min(best, s)
        fit_s, _ = timed(lambda: fit(meas, ex.final.spec))
        diag_s, _ = timed(lambda: diagnose(meas, "static,rotary"))
    out = {"runs": len(runs), "samples_per_run": args.samples, "samples": meas.n,
           "alpha_groups": len(meas.groups()), "steps": len(ex.steps) - 1,
           "added": [f"{s.added.coefficient}:{s.added.effect}" for s in ex.steps[1:]],
           "explain_s": best, "load_s": load_s, "fit_s": fit_s, "diagnose_s": diag_s,
           "target_explain_s": TARGET_EXPLAIN_S, "meets_target": best <= TARGET_EXPLAIN_S}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:>18}: {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
