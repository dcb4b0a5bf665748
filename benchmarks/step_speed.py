"""µs per env.step of HighAlphaLatDir-v0 for each model, against CartPole-v1 in the same process.

    python benchmarks/step_speed.py [--json] [--steps 20000] [--repeats 5] [--batch 10201]

Fairness: CartPole-v1 and every HighAlphaLatDir-v0 model are measured the same way, twice:
``gym.make`` (each with its default wrapper stack: TimeLimit, OrderEnforcing,
PassiveEnvChecker) and ``env.unwrapped``. Each measurement is ``--steps`` calls of
``env.step`` with a fixed cyclic action list (CartPole ``[0, 1, 1, 0]``, ours 64 uniform
actions in ±0.2), garbage collection off, time spent in ``reset`` (at episode ends)
subtracted. The repetitions are interleaved — every env once per round, the order rotated
each round — so a slow phase of the (shared, noisy) machine hits all of them; figures are
medians over ``--repeats`` rounds, and each ratio is the median of the per-round ratios
(measured side by side). The targets are judged on the ``gym.make`` figures (what a user
runs; ``measured_through`` in the JSON), the unwrapped ratios are reported next to them.

The batched figure is :class:`BatchedLatDir` stepping ``--batch`` rows at once (default
101², a region map), µs per row and step; ``batch_speedup`` is the ``gym.make`` env.step
over it. ``core_us`` times the shared core pieces one step calls with N = 1
(``Actuators.step``, ``Stepper.step``). Not a test: wall time depends on the machine.
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import time

import gymnasium as gym
import numpy as np

import highalpha_env  # noqa: F401  (registers the env)
from highalpha_env.aero import MODELS
from highalpha_env.env import BatchedLatDir, sample_initial_states

TARGETS = {"linear_vs_cartpole": 1.0, "nonlinear_vs_cartpole": 2.0, "batch_speedup": 100.0}
MEASURED_THROUGH = "gym.make (default wrappers: TimeLimit, OrderEnforcing, PassiveEnvChecker)"


def timed(fn):
    """Run ``fn`` (which returns seconds not to count) with gc off; µs total minus that."""
    gc_was = gc.isenabled()
    gc.disable()
    try:
        t0 = time.perf_counter()
        excluded = fn()
        return (time.perf_counter() - t0 - excluded) * 1e6
    finally:
        if gc_was:
            gc.enable()


def env_runner(env, actions, steps):
    """A callable: µs per ``env.step`` over ``steps`` steps with cyclic ``actions``, resets excluded."""
    env.reset(seed=0)
    acts = list(actions)
    n_act = len(acts)

    def loop():
        in_reset = 0.0
        step, reset, clock = env.step, env.reset, time.perf_counter
        for k in range(steps):
            _, _, term, trunc, _ = step(acts[k % n_act])
            if term or trunc:
                t1 = clock()
                reset()
                in_reset += clock() - t1
        return in_reset

    return lambda: timed(loop) / steps


def batch_runner(model, n_rows, steps):
    """A callable: µs per row and step of BatchedLatDir over ``steps`` steps of ``n_rows`` rows."""
    b = BatchedLatDir(model=model)
    x0 = sample_initial_states(np.random.default_rng(0), n_rows, b.state_names)
    actions = np.zeros((n_rows, b.act_dim))

    def loop():
        t1 = time.perf_counter()
        b.reset(x0)
        t_reset = time.perf_counter() - t1
        for _ in range(steps):
            b.step(actions)
        return t_reset

    return lambda: timed(loop) / (steps * n_rows)


def call_runner(f, steps):
    def loop():
        for _ in range(steps):
            f()
        return 0.0
    return lambda: timed(loop) / steps


def interleaved(runners: dict, repeats: int) -> dict:
    """{name: [µs per round]}: every runner once per round, the order rotated each round."""
    names = list(runners)
    out = {name: [] for name in names}
    for r in range(repeats):
        for name in names[r % len(names):] + names[:r % len(names)]:
            out[name].append(runners[name]())
    return out


def ratio(a, b):
    """Median of the per-round ratios a/b (each round measures both side by side)."""
    return statistics.median(x / y for x, y in zip(a, b))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--steps", type=int, default=20000, help="env steps per measurement")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds (medians are reported)")
    ap.add_argument("--batch", type=int, default=101 * 101, help="rows of the batched path")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(0)
    runners = {}
    # separate instances for the wrapped and unwrapped runs (they would share one state)
    runners["cartpole"] = env_runner(gym.make("CartPole-v1"), [0, 1, 1, 0], args.steps)
    runners["cartpole_unwrapped"] = env_runner(gym.make("CartPole-v1").unwrapped, [0, 1, 1, 0], args.steps)
    core_steps = max(1000, args.steps // 4)
    for model in MODELS:
        actions = rng.uniform(-0.2, 0.2, (64, 2)).astype(np.float32)
        runners[model] = env_runner(gym.make("HighAlphaLatDir-v0", model=model), actions, args.steps)
        runners[model + "_unwrapped"] = env_runner(gym.make("HighAlphaLatDir-v0", model=model).unwrapped,
                                                   actions, args.steps)
        runners[model + "_batch"] = batch_runner(model, args.batch, max(5, args.steps // 1000))
        b = BatchedLatDir(model=model)
        x = sample_initial_states(np.random.default_rng(0), 1, b.state_names)
        d, c = np.zeros((1, 2)), np.full((1, 2), 0.1)
        runners[model + "_actuators"] = call_runner(lambda b=b, d=d, c=c: b.actuators.step(d, c, b.dt), core_steps)
        runners[model + "_stepper"] = call_runner(lambda b=b, x=x, d=d: b.stepper.step(x, d, d), core_steps)
    t = interleaved(runners, args.repeats)
    med = {name: statistics.median(v) for name, v in t.items()}

    out = {"measured_through": MEASURED_THROUGH, "steps": args.steps, "repeats": args.repeats,
           "statistic": "median over interleaved rounds; ratios: median of per-round ratios",
           "cartpole_us": med["cartpole"], "cartpole_unwrapped_us": med["cartpole_unwrapped"], "models": {}}
    for model in MODELS:
        out["models"][model] = {
            "env_step_us": med[model], "ratio_to_cartpole": ratio(t[model], t["cartpole"]),
            "unwrapped_env_step_us": med[model + "_unwrapped"],
            "unwrapped_ratio_to_cartpole": ratio(t[model + "_unwrapped"], t["cartpole_unwrapped"]),
            "batch_us_per_env_step": med[model + "_batch"], "batch_rows": args.batch,
            "batch_speedup": ratio(t[model], t[model + "_batch"]),
            "core_us": {"actuators_step": med[model + "_actuators"], "stepper_step": med[model + "_stepper"]}}
    m = out["models"]
    lin = max(m[k]["ratio_to_cartpole"] for k in ("unsteady", "derivative"))
    out["targets"] = TARGETS
    out["meets"] = {"linear_vs_cartpole": lin <= TARGETS["linear_vs_cartpole"],
                    "nonlinear_vs_cartpole": m["nonlinear"]["ratio_to_cartpole"] <= TARGETS["nonlinear_vs_cartpole"],
                    "batch_speedup": min(v["batch_speedup"] for v in m.values()) >= TARGETS["batch_speedup"]}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"CartPole-v1: {med['cartpole']:.1f} µs/step through gym.make, {med['cartpole_unwrapped']:.1f} unwrapped")
    for model, v in m.items():
        print(f"{model:10s}: {v['env_step_us']:6.1f} µs/step = {v['ratio_to_cartpole']:.2f} × CartPole "
              f"(unwrapped {v['unwrapped_env_step_us']:.1f} µs = {v['unwrapped_ratio_to_cartpole']:.2f} ×); "
              f"batched {v['batch_us_per_env_step']:.3f} µs/env-step ({v['batch_speedup']:.0f}×); core "
              f"actuators {v['core_us']['actuators_step']:.1f} µs, stepper {v['core_us']['stepper_step']:.1f} µs")
    print("meets:", out["meets"])


if __name__ == "__main__":
    main()
