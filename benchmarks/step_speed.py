"""Step speed of HighAlphaLatDir-v0 against gymnasium's CartPole, measured side by side, in one run.

    python benchmarks/step_speed.py [--json] [--only all|vector|single] [--repeats 5]
                                    [--num-envs 1024] [--vec-steps 300] [--alpha0 40] [--steps 20000]
                                    [--batch 10201]

**Vector** (the figure that matters for training): ns per row and step of the
native vector env (``gym.make_vec(..., vectorization_mode="vector_entry_point")``, N =
``--num-envs`` rows) for each model, against gymnasium's own ``CartPoleVectorEnv`` with the
same N, both with uniformly random actions (a cyclic list of 16 action arrays) and their
own next-step autoresets: CartPole's random episodes last ~20 steps, ours end by departure
(a few rows per step at N = 1 024) or the 30 s limit, so both pay their reset path. The
Stable-Baselines3 adapter (``agents.sb3_vecenv.HighAlphaSB3VecEnv``, same-step autoreset,
one info dict per row) is measured the same way. The vector envs take turns step by step
within each round (see :func:`alternating`) and a round's figure is the median step time:
on a machine shared with other jobs, where the process is descheduled for whole
milliseconds, this is what keeps the ratios steady. Targets: ≤ 1.0 × CartPoleVectorEnv for
the linear models, ≤ 3 × for the nonlinear one.

The nonlinear row is the env as it runs by default: its :class:`~highalpha_env.dynamics.Stepper`
uses the compiled kernel (:mod:`highalpha_env.stepper_kernel`, ``"stepper_kernel": "numba"``)
where Numba is importable. The same env with the NumPy step (``Stepper(..., kernel="numpy")``)
takes turns with the others as ``"nonlinear_numpy_step"``, so that both figures come from one
run. What sets them (ratios to ``CartPoleVectorEnv`` at N = 1 024, measured side by side):

* the env's own code (actuators, reward, departure and recovery tests, autoreset) ≈ 1 ×: the
  linear models' whole step, and a floor for the nonlinear one;
* the NumPy step ≈ 3 × on top (nonlinear ≈ 4 × in all): about 55 NumPy calls per RK4 stage, each
  with a fixed cost that at N = 1 024 outweighs its arithmetic, plus 12 transcendental passes
  (tanh, sin, sqrt per stage) — the fused, in-place evaluation is already at that count;
* the compiled kernel ≈ 1 × on top (nonlinear ≈ 2 × in all): the same period row by row in SIMD
  loops; about two thirds of what is left are the scalar ``tanh`` and ``sin`` calls of libm
  (Numba from PyPI has no vector math library), the rest the arithmetic of eq. (15);
* at ``--alpha0 35`` (the hysteresis folds: stiff lag rows, a few rows sub-stepped every step)
  the NumPy step costs twice as much again (nonlinear ≈ 7.5 ×: every group of sub-stepped rows
  pays the calls of whole RK4 steps), the kernel about the same as at 40°.

**Single** (as before): µs per ``env.step`` of ``gym.make`` envs and of ``env.unwrapped``
against CartPole-v1 measured the same way (``--steps`` calls, cyclic actions, resets
excluded), the bare ``BatchedLatDir`` per row and step on ``--batch`` rows (a region map)
and the core pieces one step calls with N = 1. The single-env targets are retired (a
single env's step is not what limits training); the ratios are reported.

Fairness: every measurement runs with garbage collection off; the repetitions are
interleaved — every runner once per round, the order rotated each round — so a slow phase of
the (shared, noisy) machine hits all of them; figures are medians over ``--repeats`` rounds
and each ratio is the median of the per-round ratios (measured side by side; the vector
ratios of every round are in the JSON too). Not a test: wall time depends on the machine and
its load.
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
from highalpha_env.dynamics import Stepper
from highalpha_env.env import BatchedLatDir, sample_initial_states

TARGETS = {"vector_linear_vs_cartpole_vector": 1.0, "vector_nonlinear_vs_cartpole_vector": 3.0,
           "batch_speedup": 100.0}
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


def vec_stepper(venv, actions):
    """(step, ends): ``step(k)`` steps a gymnasium vector env (or SB3 VecEnv) once with the k-th
    cyclic action array; ``ends`` (a list) collects the number of episode ends per step."""
    sb3 = not hasattr(venv, "single_action_space")
    if sb3:
        venv.seed(0)
        venv.reset()
    else:
        venv.reset(seed=0)
    acts, ends = list(actions), []

    def step(k):
        out = venv.step(acts[k % len(acts)])
        ends.append(int(np.count_nonzero(out[2] if sb3 else out[2] | out[3])))
    return step, ends


def alternating(steppers: dict, steps: int, repeats: int, n_rows: int) -> dict:
    """{name: [ns per row-step, one per round]}: within a round the envs take turns step by step.

    Each round times ``steps`` steps of every env, one step of each in turn (the order rotated
    each round), so a slow phase of the shared machine — they last milliseconds to seconds —
    falls on all of them alike; a round's figure for an env is the median of its step times
    (robust to the steps on which the process was descheduled), per row.
    """
    names = list(steppers)
    out = {name: [] for name in names}
    clock = time.perf_counter
    for r in range(repeats):
        order = names[r % len(names):] + names[:r % len(names)]
        times = {name: [] for name in names}
        gc_was = gc.isenabled()
        gc.disable()
        try:
            for k in range(steps):
                for name in order:
                    t0 = clock()
                    steppers[name](k)
                    times[name].append(clock() - t0)
        finally:
            if gc_was:
                gc.enable()
        for name in names:
            out[name].append(statistics.median(times[name]) * 1e9 / n_rows)
    return out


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
    ap.add_argument("--only", choices=("all", "vector", "single"), default="all", help="which part to run")
    ap.add_argument("--repeats", type=int, default=5, help="interleaved rounds (medians are reported)")
    ap.add_argument("--num-envs", type=int, default=1024, help="rows of the vector envs")
    ap.add_argument("--vec-steps", type=int, default=300, help="vector-env steps per measurement")
    ap.add_argument("--alpha0", type=float, default=40.0,
                    help="trim angle of attack of the vector envs, deg (30-35: the hysteresis folds, stiff lag rows)")
    ap.add_argument("--steps", type=int, default=20000, help="single-env steps per measurement")
    ap.add_argument("--batch", type=int, default=101 * 101, help="rows of the bare batched core")
    args = ap.parse_args(argv)

    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    from agents.sb3_vecenv import HighAlphaSB3VecEnv

    rng = np.random.default_rng(0)
    runners, steppers, ends = {}, {}, {}
    N = args.num_envs
    if args.only in ("all", "vector"):
        steppers["cartpole_vector"], ends["cartpole_vector"] = vec_stepper(
            CartPoleVectorEnv(num_envs=N), [rng.integers(0, 2, N) for _ in range(16)])
        for model in MODELS:
            acts = [rng.uniform(-1, 1, (N, 2)).astype(np.float32) for _ in range(16)]
            steppers[model + "_vector"], ends[model + "_vector"] = vec_stepper(
                gym.make_vec("HighAlphaLatDir-v0", num_envs=N, vectorization_mode="vector_entry_point", model=model,
                             alpha0=args.alpha0),
                acts)
            steppers[model + "_sb3"], ends[model + "_sb3"] = vec_stepper(HighAlphaSB3VecEnv(N, model=model, alpha0=args.alpha0),
                                                                       acts)
        # the same nonlinear vector env with the NumPy step in place of the compiled kernel (side by side)
        venv = gym.make_vec("HighAlphaLatDir-v0", num_envs=N, vectorization_mode="vector_entry_point", model="nonlinear",
                            alpha0=args.alpha0)
        core = venv.unwrapped.core
        kernel_used = core.stepper.kernel
        core.stepper = Stepper(core.dyn, core.dt, kernel="numpy")
        steppers["nonlinear_numpy_vector"], ends["nonlinear_numpy_vector"] = vec_stepper(venv, acts)
    if args.only in ("all", "single"):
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
    t = interleaved(runners, args.repeats) if runners else {}
    if steppers:
        t.update(alternating(steppers, args.vec_steps, args.repeats, N))
    med = {name: statistics.median(v) for name, v in t.items()}

    out = {"repeats": args.repeats, "statistic": "median over interleaved rounds; ratios: median of per-round ratios",
           "machine_note": "shared 2-core machine, other jobs running: read the ratios, not the absolute times",
           "targets": TARGETS, "meets": {}}
    if "cartpole_vector" in t:
        vec = {"num_envs": N, "steps": args.vec_steps, "alpha0_deg": args.alpha0, "cartpole_vector_ns_per_row_step": med["cartpole_vector"],
               "cartpole_episode_ends_per_step": float(np.mean(ends["cartpole_vector"])),
               "statistic": "per round: median step time per row; then the median over rounds",
               "models": {}}
        for model in MODELS:
            vec["models"][model] = {
                "vector_ns_per_row_step": med[model + "_vector"],
                "vector_ratio_to_cartpole_vector": ratio(t[model + "_vector"], t["cartpole_vector"]),
                "vector_ratio_per_round": [x / y for x, y in zip(t[model + "_vector"], t["cartpole_vector"])],
                "episode_ends_per_step": float(np.mean(ends[model + "_vector"])),
                "sb3_ns_per_row_step": med[model + "_sb3"],
                "sb3_ratio_to_cartpole_vector": ratio(t[model + "_sb3"], t["cartpole_vector"])}
        vec["models"]["nonlinear"]["stepper_kernel"] = kernel_used
        t_np = t["nonlinear_numpy_vector"]
        vec["nonlinear_numpy_step"] = {
            "stepper_kernel": "numpy", "vector_ns_per_row_step": med["nonlinear_numpy_vector"],
            "vector_ratio_to_cartpole_vector": ratio(t_np, t["cartpole_vector"]),
            "vector_ratio_per_round": [x / y for x, y in zip(t_np, t["cartpole_vector"])],
            "episode_ends_per_step": float(np.mean(ends["nonlinear_numpy_vector"])),
            "ratio_to_kernel": ratio(t_np, t["nonlinear_vector"])}
        out["vector"] = vec
        vm = vec["models"]
        lin = max(vm[k]["vector_ratio_to_cartpole_vector"] for k in ("unsteady", "derivative"))
        out["meets"]["vector_linear_vs_cartpole_vector"] = lin <= TARGETS["vector_linear_vs_cartpole_vector"]
        out["meets"]["vector_nonlinear_vs_cartpole_vector"] = (
            vm["nonlinear"]["vector_ratio_to_cartpole_vector"] <= TARGETS["vector_nonlinear_vs_cartpole_vector"])
    if "cartpole" in t:
        single = {"measured_through": MEASURED_THROUGH, "steps": args.steps, "cartpole_us": med["cartpole"],
                  "cartpole_unwrapped_us": med["cartpole_unwrapped"], "models": {}}
        for model in MODELS:
            single["models"][model] = {
                "env_step_us": med[model], "ratio_to_cartpole": ratio(t[model], t["cartpole"]),
                "unwrapped_env_step_us": med[model + "_unwrapped"],
                "unwrapped_ratio_to_cartpole": ratio(t[model + "_unwrapped"], t["cartpole_unwrapped"]),
                "batch_us_per_env_step": med[model + "_batch"], "batch_rows": args.batch,
                "batch_speedup": ratio(t[model], t[model + "_batch"]),
                "core_us": {"actuators_step": med[model + "_actuators"], "stepper_step": med[model + "_stepper"]}}
        out["single"] = single
        out["meets"]["batch_speedup"] = (min(v["batch_speedup"] for v in single["models"].values())
                                         >= TARGETS["batch_speedup"])
    if args.json:
        print(json.dumps(out, indent=2))
        return
    if "vector" in out:
        v = out["vector"]
        print(f"CartPoleVectorEnv, N = {N}: {v['cartpole_vector_ns_per_row_step']:.0f} ns per row-step")
        for model, m in v["models"].items():
            print(f"{model:10s}: vector env {m['vector_ns_per_row_step']:5.0f} ns = "
                  f"{m['vector_ratio_to_cartpole_vector']:.2f} × CartPoleVectorEnv "
                  f"({m['episode_ends_per_step']:.1f} episode ends per step); SB3 VecEnv "
                  f"{m['sb3_ns_per_row_step']:5.0f} ns = {m['sb3_ratio_to_cartpole_vector']:.2f} ×")
        m = v["nonlinear_numpy_step"]
        print(f"nonlinear with the NumPy step (the kernel is {v['models']['nonlinear']['stepper_kernel']}): "
              f"{m['vector_ns_per_row_step']:5.0f} ns = {m['vector_ratio_to_cartpole_vector']:.2f} × "
              f"CartPoleVectorEnv, {m['ratio_to_kernel']:.2f} × the kernel's")
    if "single" in out:
        sg = out["single"]
        print(f"CartPole-v1: {sg['cartpole_us']:.1f} µs/step through gym.make, {sg['cartpole_unwrapped_us']:.1f} unwrapped")
        for model, v in sg["models"].items():
            print(f"{model:10s}: {v['env_step_us']:6.1f} µs/step = {v['ratio_to_cartpole']:.2f} × CartPole "
                  f"(unwrapped {v['unwrapped_env_step_us']:.1f} µs = {v['unwrapped_ratio_to_cartpole']:.2f} ×); "
                  f"batched {v['batch_us_per_env_step']:.3f} µs/env-step ({v['batch_speedup']:.0f}×); core "
                  f"actuators {v['core_us']['actuators_step']:.1f} µs, stepper {v['core_us']['stepper_step']:.1f} µs")
    print("meets:", out["meets"])


if __name__ == "__main__":
    main()
