"""Seed table of RL trainings: ``eval.py``'s figures of each policy beside ``lqr-bryson``'s, the
ratios the smoothness / attraction / convergence targets are set in, and per recipe the mean and
the worst seed.

    python tools/rl_seed_table.py --out docs/results/rl_seeds.json \\
        ppo_caps_s0=runs/ppo_s0/ppo_unsteady_a40.safetensors ppo_caps_s1=... [--eval-json E.json ...]

Each ``NAME=PATH`` is a policy file (safetensors + its JSON). A recipe is the name without a
trailing ``_s<seed>``. Without ``--eval-json`` the policies are flown by
``python eval.py --controllers lqr-bryson,<copies named NAME>`` (``eval.py`` names a file
controller by its stem, so the files are copied to ``out/rl_seed_table/NAME.*`` first); with
it, the figures come from those ``eval.py`` JSONs (each must hold ``lqr-bryson`` and the names).
``--keep OLD.json`` keeps the rows of an earlier table of this tool (e.g. the ``--out`` file
itself, so a pilot table grows run by run) except those named again; its ``lqr-bryson`` must
be the one measured now, or the ratios would not compare.

Targets (unsteady model, α0 = 40°): travel ≤ 3 × lqr-bryson's, success ≥ 0.95, task attraction
≥ 1.05 × lqr-bryson's, convergence coverage ≥ lqr-bryson's.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

FIGURES = ("success_rate", "attraction_fraction", "travel_deg", "action_rate_rms_dps", "coverage_recoverable_task",
           "coverage_convergence")
#: per figure: True when larger is better (the worst seed is the minimum), else the maximum
LARGER_BETTER = {"success_rate": True, "attraction_fraction": True, "travel_deg": False, "action_rate_rms_dps": False,
                 "coverage_recoverable_task": True, "coverage_convergence": True}
TARGETS = {"travel_x": 3.0, "success_rate": 0.95, "attraction_x": 1.05, "convergence_x": 1.0}


def _pair(s: str):
    if "=" not in s:
        raise argparse.ArgumentTypeError(f"{s!r} must be NAME=PATH.safetensors")
    name, path = s.split("=", 1)
    if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        raise argparse.ArgumentTypeError(f"name {name!r}: letters, digits, _ . - only (it becomes a file stem)")
    return name, Path(path)


def row(name: str, figs: dict, ref: dict, meta: dict) -> dict:
    """One table row: the figures, their ratios to ``ref`` (lqr-bryson's) and which targets they meet."""
    r = {"name": name, "recipe": re.sub(r"_s\d+$", "", name), "seed": meta.get("seed"), "steps": meta.get("steps"),
         "train_command": meta.get("command"), **{k: figs[k] for k in FIGURES},
         "travel_x": figs["travel_deg"] / ref["travel_deg"],
         "attraction_x": figs["attraction_fraction"] / ref["attraction_fraction"],
         "convergence_x": figs["coverage_convergence"] / ref["coverage_convergence"]}
    r["meets"] = {"travel": r["travel_x"] <= TARGETS["travel_x"], "success": r["success_rate"] >= TARGETS["success_rate"],
                  "attraction": r["attraction_x"] >= TARGETS["attraction_x"],
                  "convergence": r["convergence_x"] >= TARGETS["convergence_x"]}
    return r


def kept_rows(old_path: Path, ref: dict, names: set) -> list:
    """The rows of the earlier table ``old_path`` not in ``names``; refuse a different reference."""
    old = json.loads(old_path.read_text())
    for k in FIGURES:
        a, b = old["reference"][k], ref[k]
        if not abs(a - b) <= 1e-9 * max(1.0, abs(b)):
            raise SystemExit(f"--keep {old_path}: its lqr-bryson {k} = {a!r}, measured now {b!r}; the ratios "
                             f"of the kept rows would not compare (rerun those rows instead)")
    return [r for r in old["rows"] if r["name"] not in names]


def summary(rows: list) -> list:
    """Per recipe: the number of seeds, the mean and the worst seed of every figure and ratio."""
    out = []
    for recipe in dict.fromkeys(r["recipe"] for r in rows):
        rs = [r for r in rows if r["recipe"] == recipe]
        s = {"recipe": recipe, "seeds": len(rs)}
        for k in (*FIGURES, "travel_x", "attraction_x", "convergence_x"):
            big = LARGER_BETTER.get(k, k != "travel_x")
            vals = [r[k] for r in rs]
            s[f"{k}_mean"] = sum(vals) / len(vals)
            s[f"{k}_worst"] = min(vals) if big else max(vals)
        s["all_seeds_meet"] = {t: all(r["meets"][t] for r in rs) for t in rs[0]["meets"]}
        out.append(s)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("policies", nargs="+", type=_pair, metavar="NAME=PATH")
    ap.add_argument("--out", required=True, metavar="OUT.json")
    ap.add_argument("--keep", metavar="OLD.json",
                    help="keep the rows of this earlier table of the tool (not those named again)")
    ap.add_argument("--eval-json", action="append", default=[], metavar="E.json",
                    help="eval.py JSONs holding lqr-bryson and the names (default: fly them now)")
    args = ap.parse_args(argv)
    metas = {}
    for name, path in args.policies:
        j = path.with_suffix(".json")
        if not j.is_file():
            ap.error(f"{name}: no policy JSON {j} beside {path}")
        metas[name] = json.loads(j.read_text())
    evals = [json.loads(Path(e).read_text()) for e in args.eval_json]
    if not evals:
        tmp = Path("out/rl_seed_table")
        tmp.mkdir(parents=True, exist_ok=True)
        for name, path in args.policies:
            meta = dict(metas[name])
            shutil.copy(path, tmp / f"{name}.safetensors")
            meta["network"] = {**meta["network"], "weights": f"{name}.safetensors"}
            (tmp / f"{name}.json").write_text(json.dumps(meta))
        ctrls = ",".join(["lqr-bryson"] + [str(tmp / f"{n}.safetensors") for n, _ in args.policies])
        ej = tmp / "eval.json"
        subprocess.run([sys.executable, "eval.py", "--controllers", ctrls, "--json", str(ej), "--plot",
                        str(ej.with_suffix(".png")), "--quiet"], check=True)
        evals = [json.loads(ej.read_text())]
    rows, ref = [], None
    for name, _ in args.policies:
        src = next((e for e in evals if name in e["controllers"]), None)
        if src is None:
            ap.error(f"{name}: in none of the eval JSONs")
        ref_here = src["controllers"]["lqr-bryson"]
        ref = ref or ref_here
        rows.append(row(name, src["controllers"][name], ref_here, metas[name]))
    if args.keep:
        rows = kept_rows(Path(args.keep), ref, {r["name"] for r in rows}) + rows
    out = {"command": "python tools/rl_seed_table.py " + " ".join(shlex.quote(a) for a in
                                                                  (sys.argv[1:] if argv is None else argv)),
           "reference": {"name": "lqr-bryson", **{k: ref[k] for k in FIGURES}}, "targets": TARGETS,
           "rows": rows, "recipes": summary(rows)}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1) + "\n")
    for s in out["recipes"]:
        print(f"{s['recipe']:28s} seeds {s['seeds']}  success {s['success_rate_mean']:.3f} (worst "
              f"{s['success_rate_worst']:.3f})  attraction x{s['attraction_x_mean']:.3f} (worst {s['attraction_x_worst']:.3f})"
              f"  travel x{s['travel_x_mean']:.2f} (worst {s['travel_x_worst']:.2f})  convergence x"
              f"{s['convergence_x_mean']:.3f} (worst {s['convergence_x_worst']:.3f})")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
