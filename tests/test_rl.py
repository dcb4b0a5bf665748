"""SAC/PPO stabilisers: observation history, the policy wrapper, train.py, the shipped policies."""

import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import highalpha_env  # noqa: F401  (registers the env)
from agents.rl import (EVAL_SET, EVAL_SET_VERSION, HYPERPARAMS, PRETRAINED_DIR, ObsProcessor, RLPolicy,
                       eval_initial_states, fly, hyperparams, load_policy, obs_scale, summarize)
from highalpha_env.env import BatchedLatDir

ROOT = Path(__file__).resolve().parents[1]
NAMES = ("beta", "p", "r", "phi", "delta_t", "delta_a")
SHIPPED = [f"{a}_{m}_a40" for m in ("unsteady", "nonlinear") for a in ("sac", "ppo")]


# ---------------------------------------------------------------- observation processing
def test_processor_stacks_newest_first_with_stride_and_restarts_rows():
    proc = ObsProcessor(NAMES, n_stack=3, stride=2)
    s = obs_scale(NAMES)
    o = lambda v: np.full((2, 6), float(v)) * s  # noqa: E731  (scaled value v in every entry)
    f = proc.reset(o(0))
    assert f.shape == (2, 18) and np.all(f == 0)
    for v in range(1, 6):
        f = proc.push(o(v))
    # samples t = 5, 3, 1 (stride 2), newest first
    assert np.allclose(f[0].reshape(3, 6), np.array([5, 3, 1])[:, None])
    f = proc.push(o(6) + 0.0, episode_start=np.array([False, True]))
    assert np.allclose(f[0].reshape(3, 6), np.array([6, 4, 2])[:, None])
    assert np.allclose(f[1], 6)  # restarted row: history filled with its first observation


def test_diff_features_are_rates_of_change():
    proc = ObsProcessor(NAMES, n_stack=3, stride=1, features="diff", dt=0.02)
    s = obs_scale(NAMES)
    proc.reset(np.zeros((1, 6)))
    for k in range(1, 4):  # z = 0.01 k: rate 0.5 1/s; then a jump to 0.1
        f = proc.push(np.full((1, 6), 0.01 * k) * s)
    assert np.allclose(f.reshape(3, 6), [[0.03] * 6, [0.5] * 6, [0.5] * 6])
    f = proc.push(np.full((1, 6), 0.1) * s)
    assert np.allclose(f.reshape(3, 6), [[0.1] * 6, [3.5] * 6, [0.5] * 6])
    assert ObsProcessor.from_config(proc.config()).config() == proc.config()


def test_processor_rejects_bad_shapes_and_settings():
    proc = ObsProcessor(NAMES, 2)
    with pytest.raises(ValueError, match=r"shape \(N, 6\)"):
        proc.reset(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="n_stack"):
        ObsProcessor(NAMES, 0)
    with pytest.raises(ValueError, match="stride"):
        ObsProcessor(NAMES, 2, stride=0)
    with pytest.raises(ValueError, match="features"):
        ObsProcessor(NAMES, 2, features="delta")


def test_hyperparameter_overrides_are_checked():
    before = HYPERPARAMS["ppo"]["n_stack"]
    assert hyperparams("ppo", {"n_stack": before + 1})["n_stack"] == before + 1
    assert HYPERPARAMS["ppo"]["n_stack"] == before  # a copy is changed, not the documented dict
    with pytest.raises(ValueError, match="unknown ppo hyperparameter 'nstack'"):
        hyperparams("ppo", {"nstack": 2})
    with pytest.raises(ValueError, match="unknown algo 'ddpg'"):
        hyperparams("ddpg")


def test_eval_set_is_fixed():
    x = eval_initial_states(("beta", "p", "r", "phi", "Cl_d", "Cn_d"))
    assert x.shape == (EVAL_SET["random"] + EVAL_SET["grid"] ** 2, 6)
    assert np.array_equal(x, eval_initial_states(("beta", "p", "r", "phi", "Cl_d", "Cn_d")))
    assert np.all(x[:, 4:] == 0)
    with pytest.raises(ValueError, match="version"):
        eval_initial_states(("beta", "p", "r", "phi"), version=EVAL_SET_VERSION + 1)


# ---------------------------------------------------------------- train.py end to end
@pytest.fixture(scope="module")
def tiny_ppo(tmp_path_factory):
    """train.py for 1024 steps (2 envs x 256 steps x 2 updates, no warm start): a real, untrained model."""
    out = tmp_path_factory.mktemp("ppo")
    r = subprocess.run([sys.executable, "train.py", "--algo", "ppo", "--model", "unsteady", "--alpha0", "40",
                        "--steps", "1024", "--seed", "3", "--out", str(out), "--no-progress",
                        "--set", "n_envs=2", "--set", "n_steps=256", "--set", "batch_size=128",
                        "--set", "n_epochs=1", "--set", "warm_start=null", "--eval-freq", "512"],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return out


def test_train_writes_a_model_that_loads_and_predicts(tiny_ppo):
    zp = tiny_ppo / "ppo_unsteady_a40.zip"
    meta = json.loads(zp.with_suffix(".json").read_text())
    assert meta["algo"] == "ppo" and meta["seed"] == 3 and meta["steps"] == 1024
    assert "train.py" in meta["command"] and "--steps 1024" in meta["command"]
    assert meta["wall_time_s"] > 0 and set(meta["versions"]) >= {"stable_baselines3", "torch", "gymnasium"}
    assert meta["evaluation"]["eval_set_version"] == EVAL_SET_VERSION
    assert 0.0 <= meta["evaluation"]["all"]["success_rate"] <= 1.0
    assert meta["hyperparameters"]["n_envs"] == 2
    hist = json.loads((tiny_ppo / "evaluations.json").read_text())
    assert [h["timesteps"] for h in hist] == [0, 512, 1024]  # the start, then every --eval-freq
    pol = load_policy(zp)
    env = gym.make("HighAlphaLatDir-v0")
    obs, _ = env.reset(seed=0)
    a, state = pol.predict(obs)
    assert a.shape == (2,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1) and state is None
    env.step(a)
    A, _ = pol.predict(np.zeros((7, 6)), episode_start=np.ones(7, bool))
    assert A.shape == (7, 2)
    assert (tiny_ppo / "last.zip").is_file() and load_policy(tiny_ppo / "last.zip").proc.n_stack == meta["policy"]["n_stack"]


def test_batched_predict_keeps_one_history_per_row(tiny_ppo):
    """Rows of a batch see their own history: the batch equals each row flown alone."""
    pol = load_policy(tiny_ppo / "ppo_unsteady_a40.zip")
    assert pol.proc.n_stack > 1  # the shipped design has memory, so this test means something
    rng = np.random.default_rng(0)
    obs = rng.normal(0, 0.1, (6, 3, 6))
    pol.reset()
    batch = [pol.predict(obs[k], episode_start=np.full(3, k == 0))[0] for k in range(6)]
    for i in range(3):
        pol.reset()
        alone = [pol.predict(obs[k, i])[0] for k in range(6)]
        assert np.allclose(np.array(batch)[:, i], alone, atol=1e-6)
    # a restart of one row does not touch the others
    pol.reset()
    for k in range(3):
        pol.predict(obs[k])
    ref = pol.proc.hist.copy()
    pol.predict(obs[3], episode_start=np.array([True, False, False]))
    assert np.allclose(pol.proc.hist[1:, :-1], ref[1:, 1:]) and np.allclose(pol.proc.hist[0], pol.proc.hist[0, -1])


def test_policy_works_in_sb3_evaluate_policy(tiny_ppo):
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy
    pol = load_policy(tiny_ppo / "ppo_unsteady_a40.zip")
    venv = make_vec_env("HighAlphaLatDir-v0", n_envs=2, seed=0, env_kwargs={"alpha0": 40})
    mean, _ = evaluate_policy(pol, venv, n_eval_episodes=2)
    assert np.isfinite(mean) and mean <= 0


def test_warm_start_imitates_the_teacher_and_sets_the_exploration():
    """A short DAgger warm start: the PPO policy mean moves to the teacher's actions."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from agents.rl import TrainEnv, _rollouts, warm_start
    venv = make_vec_env(lambda: TrainEnv(n_stack=2, action_repeat=5, features="diff", cost="l1"), n_envs=1, seed=0)
    agent = PPO("MlpPolicy", venv, n_steps=64, batch_size=64, device="cpu", seed=0)
    proc = venv.envs[0].env.proc
    kw = {"cost": "l1", "reward_scale": 0.1, "success_bonus": 1.0, "p_wide": 0.5, "wide_p_dps": 60.0}
    feats, acts, _, alive = _rollouts("lqr-bryson", "unsteady", 40.0, ObsProcessor.from_config(proc.config()),
                                      kw, 0.98, 20, seed=7, duration_s=3.0)
    X, Y = torch.as_tensor(feats[alive]), torch.as_tensor(acts[alive])

    def mse():
        with torch.no_grad():
            return float(((agent.policy._predict(X, deterministic=True) - Y) ** 2).mean())

    before = mse()
    info = warm_start(agent, "lqr-bryson", "unsteady", 40.0, ObsProcessor.from_config(proc.config()), 0.98, kw,
                      -1.5, seed=0, n_rows=40, iterations=2, epochs=3)
    assert mse() < 0.5 * before
    assert np.allclose(agent.policy.log_std.detach().numpy(), -1.5)
    assert [h["iteration"] for h in info["iterations"]] == [0, 1] and info["teacher"] == "lqr-bryson"


def test_train_cli_errors():
    def run(*args):
        return subprocess.run([sys.executable, "train.py", *args], cwd=ROOT, capture_output=True, text=True,
                              timeout=120)
    r = run("--algo", "ddpg", "--steps", "10", "--out", "/tmp/x")
    assert r.returncode == 2 and "invalid choice: 'ddpg'" in r.stderr
    r = run("--algo", "sac", "--model", "linear", "--steps", "10", "--out", "/tmp/x")
    assert r.returncode == 2 and "invalid choice: 'linear'" in r.stderr
    r = run("--algo", "sac", "--steps", "0", "--out", "/tmp/x")
    assert r.returncode == 2 and "must be an integer > 0" in r.stderr
    r = run("--algo", "sac", "--steps", "10", "--out", "/tmp/x", "--set", "gama=0.9")
    assert r.returncode == 2 and "unknown sac hyperparameter 'gama'" in r.stderr


def test_load_policy_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no SB3 model"):
        load_policy(tmp_path / "missing.zip")
    bad = tmp_path / "bad.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a loadable SAC or PPO model"):
        load_policy(bad)


# ---------------------------------------------------------------- shipped policies
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_policy_recovers_what_its_json_states(name):
    zp = PRETRAINED_DIR / f"{name}.zip"
    assert zp.is_file(), f"{name}.zip is not shipped in agents/pretrained/"
    assert zp.stat().st_size < 1_000_000 and zp.with_suffix(".json").stat().st_size < 1_000_000
    meta = json.loads(zp.with_suffix(".json").read_text())
    assert meta["evaluation"]["eval_set_version"] == EVAL_SET_VERSION
    assert meta["alpha0"] == 40.0 and f"--model {meta['model']}" in meta["command"]
    pol = load_policy(zp)
    assert isinstance(pol, RLPolicy) and pol.proc.config() == meta["policy"]
    core = BatchedLatDir(model=meta["model"], alpha0=40.0)
    x0 = eval_initial_states(core.state_names)[:EVAL_SET["random"]]  # the random starts of the set
    got = summarize(fly(pol, core, x0))["success_rate"]
    assert got >= meta["evaluation"]["random"]["success_rate"] - 0.05
