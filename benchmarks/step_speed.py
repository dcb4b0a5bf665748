"""µs per env.step of HighAlphaLatDir-v0 for each model, against CartPole-v1 in the same process.

    python benchmarks/step_speed.py [--json] [--steps 20000] [--batch 10201]

Both envs are built by ``gym.make`` (the same TimeLimit/OrderEnforcing/PassiveEnvChecker
stack) and stepped with fixed actions; time spent in ``reset`` is measured and subtracted.
Each figure is the best of three repetitions (the machine is shared). The batched figure is
:class:`BatchedLatDir` stepping ``--batch`` rows at once (default 101², a region map), per
row and step. ``core_us`` times the shared core pieces one step calls with N = 1
(``Actuators.step``, ``Stepper.step``), which bound what the env can reach.
Not a test: wall time depends on the machine.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import highalpha_env  # noqa: F401  (registers the env)
from highalpha_env.aero import MODELS
from highalpha_env.env import BatchedLatDir, sample_initial_states

TARGETS = {"linear_vs_cartpole": 1.0, "nonlinear_vs_cartpole": 2.0, "batch_speedup": 100.0}


def best_of(fn, repeats=3):
    return min(fn() for _ in range(repeats))


def env_step_us(env, actions, steps):
    """Mean µs per ``env.step`` over ``steps`` steps, resets excluded."""
    env.reset(seed=0)
    n_act = len(actions)

    def once():
        in_reset = 0.0
        t0 = time.perf_counter()
        for k in range(steps):
            _, _, term, trunc, _ = env.step(actions[k % n_act])
            if term or trunc:
                t1 = time.perf_counter()
                env.reset()
                in_reset += time.perf_counter() - t1
        return (time.perf_counter() - t0 - in_reset) / steps * 1e6

    return best_of(once)


def batch_step_us(model, n_rows, steps):
    """µs per row and step of BatchedLatDir over ``steps`` steps of ``n_rows`` rows."""
    b = BatchedLatDir(model=model)
    x0 = sample_initial_states(np.random.default_rng(0), n_rows, b.state_names)
    actions = np.zeros((n_rows, b.act_dim))

    def once():
        b.reset(x0)
        t0 = time.perf_counter()
        for _ in range(steps):
            b.step(actions)
        return (time.perf_counter() - t0) / (steps * n_rows) * 1e6

    return best_of(once)


def core_us(model, steps):
    """µs per call of the shared Actuators.step and Stepper.step with N = 1."""
    b = BatchedLatDir(model=model)
    x, d, c = sample_initial_states(np.random.default_rng(0), 1, b.state_names), np.zeros((1, 2)), np.full((1, 2), 0.1)

    def timed(f):
        def once():
            t0 = time.perf_counter()
            for _ in range(steps):
                f()
            return (time.perf_counter() - t0) / steps * 1e6
        return best_of(once)

    return {"actuators_step": timed(lambda: b.actuators.step(d, c, b.dt)),
            "stepper_step": timed(lambda: b.stepper.step(x, d, d))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print JSON")
    ap.add_argument("--steps", type=int, default=20000, help="env steps per repetition")
    ap.add_argument("--batch", type=int, default=101 * 101, help="rows of the batched path")
    args = ap.parse_args(argv)

    cart = env_step_us(gym.make("CartPole-v1"), [0, 1, 1, 0], args.steps)
    rng = np.random.default_rng(0)
    out = {"cartpole_us": cart, "models": {}}
    for model in MODELS:
        env = gym.make("HighAlphaLatDir-v0", model=model)
        actions = rng.uniform(-0.2, 0.2, (64, 2)).astype(np.float32)
        single = env_step_us(env, actions, args.steps)
        batch = batch_step_us(model, args.batch, max(5, args.steps // 1000))
        out["models"][model] = {"env_step_us": single, "ratio_to_cartpole": single / cart,
                                "batch_us_per_env_step": batch, "batch_rows": args.batch,
                                "batch_speedup": single / batch, "core_us": core_us(model, args.steps // 4)}
    lin = max(out["models"][m]["ratio_to_cartpole"] for m in ("unsteady", "derivative"))
    out["targets"] = TARGETS
    out["meets"] = {"linear_vs_cartpole": lin <= TARGETS["linear_vs_cartpole"],
                    "nonlinear_vs_cartpole": out["models"]["nonlinear"]["ratio_to_cartpole"]
                    <= TARGETS["nonlinear_vs_cartpole"],
                    "batch_speedup": min(m["batch_speedup"] for m in out["models"].values())
                    >= TARGETS["batch_speedup"]}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    print(f"CartPole-v1: {cart:.1f} µs/step")
    for model, m in out["models"].items():
        print(f"{model:10s}: {m['env_step_us']:6.1f} µs/step = {m['ratio_to_cartpole']:.2f} × CartPole; "
              f"batched {m['batch_us_per_env_step']:.3f} µs/env-step ({m['batch_speedup']:.0f}×); core "
              f"actuators {m['core_us']['actuators_step']:.1f} µs, stepper {m['core_us']['stepper_step']:.1f} µs")
    print("meets:", out["meets"])


if __name__ == "__main__":
    main()
