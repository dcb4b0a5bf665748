"""SAC and PPO stabilisers for ``HighAlphaLatDir-v0`` (Stable-Baselines3), as SB3-style policies.

Everything the RL agents need lives here; ``train.py`` is a thin command line over :func:`train`.

* :data:`HYPERPARAMS` — the one documented place for every setting of each algorithm,
  including the environment-side choices (observation memory, training start distribution,
  training reward).
* :class:`ObsProcessor` — fixed observation scaling and a per-row frame history, batched.
  The *same* code runs inside the training wrapper (N = 1) and inside the policy.
* :class:`TrainEnv` — the gymnasium wrapper the agents are trained on.
* :class:`RLPolicy` / :func:`load_policy` — a trained model behind the SB3 interface
  ``predict(obs, state=None, episode_start=None, deterministic=True)`` on the env's *raw*
  physical observations (rad, rad/s), single ``(obs_dim,)`` or batched ``(N, obs_dim)``: the
  scaling and the frame history are applied inside, the history of a row is refilled when its
  ``episode_start`` is true (or when the batch size changes, or after :meth:`RLPolicy.reset`).
  So the same object flies in the single env, in SB3's ``evaluate_policy`` and on the
  batched grid of :func:`highalpha_env.analysis.regions.attraction_mask`, like the LQR.
* :func:`fly` — a batched closed-loop flight of any policy from given initial states (success,
  recovery time, control effort), used by the evaluation callback and by ``eval.py`` for
  every controller alike.
* :data:`EVAL_SET_VERSION`, :func:`eval_initial_states` — the fixed, versioned set of initial
  conditions of the evaluation callback and of the shipped policies' JSON.
* :func:`warm_start` — imitation of a classical teacher (behaviour cloning, then DAgger), the
  starting point of the shipped PPO policies.

Observation design (pilot runs, numbers in the README section "Controllers compared"): the
env's ``observe="measured"`` hides the lag states C_l,d, C_n,d. Without memory a policy sees
(β, p, r, φ, δ) only; with a short history it can infer the aerodynamic moment (and hence
the lag states) from the change of p and r between samples. The observation is therefore
scaled by fixed physical scales (the departure limits, 20° for the deflections: no running
statistics to drift or to ship) and kept over ``n_stack`` decisions, passed as the newest
sample and the rates of change between samples (``features="diff"``). The policy decides
every ``action_repeat`` control periods (10 Hz) and holds its command in between; the env
and its actuators run at 50 Hz as for every controller. Without memory no pilot agent (and
no imitation of the estimator-based LQR) stabilised the aircraft; with it they did.
"""

from __future__ import annotations

import copy
import json
import math
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from highalpha_env.env import (DEPARTURE, EPISODE_S, REWARD, BatchedLatDir,
                               in_recovery_box, sample_initial_states)

PRETRAINED_DIR = Path(__file__).resolve().parent / "pretrained"
ALGOS = ("sac", "ppo")

#: Version of :func:`eval_initial_states`. Bump it when the set changes: figures in the JSON of
#: a shipped policy are only comparable between equal versions.
EVAL_SET_VERSION = 1
#: The fixed evaluation set: ``random`` starts from the env's START distribution with ``seed``,
#: plus the ``grid`` × ``grid`` lattice of the (β, p) slice over ``bounds`` (deg, deg/s; r, φ,
#: lag states 0), the region the attraction maps measure, at a coarse resolution.
EVAL_SET = {"random": 100, "seed": 20261213, "grid": 11, "bounds": ((-25.0, 25.0), (-60.0, 60.0))}

#: Training start distribution: with probability ``p_wide`` a start uniform in the ``wide`` box
#: (|β| ≤ 24°, |p| ≤ 60°/s: the (β, p) slice the attraction maps cover, r and φ a little off
#: zero), otherwise the env's START distribution (|β0| 5–20°, small rates).
TRAIN_START = {"p_wide": 0.5, "wide": {"beta_deg": 24.0, "p_dps": 60.0, "r_dps": 10.0, "phi_deg": 10.0}}

_COMMON = {
    # --- observation (env side) ---------------------------------------------------------
    "n_stack": 4,        # samples in the frame history (1: no memory); pilot in the README
    "stride": 1,         # decisions between stacked samples
    "features": "diff",  # "stack": the samples themselves; "diff": newest sample + rates of change
    "action_repeat": 5,  # control periods per decision: the policy decides at 10 Hz, the env runs at 50 Hz
    # --- training task (env side) -------------------------------------------------------
    "cost": "l1",        # "env": c = the env's quadratic bracket; "l1": c = Σ|x_i|/limit_i + 0.1 Σ|δ|/20°
    "reward_scale": 0.1,  # r_train = reward_scale · (−c + bonus·[in box]) per control period
    "success_bonus": 1.0,  # per control period inside the RECOVERY box, in units of c (a state at its limit = 1)
    # departure: −reward_scale · c_max / (1 − γ), the discounted cost of sitting at the limits for ever
    "p_wide": 0.5,       # share of training starts from the wide box of TRAIN_START (the rest: START)
    "wide_p_dps": 60.0,  # roll-rate half-width of the wide box, deg/s (the slice spans ±120)
    "episode_s": 15.0,   # training episode length, s (eval flights are 30 s); truncation is bootstrapped
    "normalize_reward": False,  # SB3 VecNormalize on the reward only (training-time; nothing to ship)
    "net_arch": [64, 64],
    "activation": "relu",
}

#: Hyperparameters, one dict per algorithm. Keys of ``_COMMON`` configure the environment
#: side (observation history, decision rate, training task); ``n_envs`` the number of SB3
#: vectorised envs (``DummyVecEnv``); every other key goes to the SB3 constructor unchanged.
#: SB3's timesteps (``--steps``) count decisions: env control periods = steps · action_repeat.
HYPERPARAMS = {
    "sac": {
        **_COMMON,
        "n_envs": 1,
        "learning_rate": 1e-3,
        "buffer_size": 300_000,
        "learning_starts": 5_000,  # decisions of uniform random actions first (wide exploration)
        "batch_size": 256,
        "gamma": 0.98,          # per decision (0.1 s): a 5 s horizon, 1.7 time constants of the unstable mode
        "tau": 0.01,
        "train_freq": 8,        # decisions between updates ...
        "gradient_steps": 4,    # ... and gradient steps per update: 0.5 per decision, ~4x faster than 1:1
        "ent_coef": "auto",
    },
    "ppo": {
        # PPO from scratch found no stabilising policy in 8 pilot configurations (up to 2.5 M
        # decisions; README): it starts from an imitation of lqr-bryson (behaviour cloning +
        # DAgger, :func:`warm_start`) and PPO fine-tunes that on the training reward, slowly.
        **_COMMON,
        "n_envs": 8,
        "warm_start": "lqr-bryson",  # None: from scratch; or the classical teacher to imitate first
        "warm_start_log_std": -1.5,  # action log-std after the warm start (std 0.22 of the ±20° range)
        "learning_rate": 5e-5,  # small: fine-tuning; 1e-4 drifted off the imitation within 100 k decisions
        "n_steps": 256,         # per env: 2048 decisions per update
        "batch_size": 256,
        "n_epochs": 10,
        "gamma": 0.98,
        "gae_lambda": 0.95,
        "clip_range": 0.1,
        "ent_coef": 0.0,
        "log_std_init": 0.0,    # from scratch: initial action std 1 (of the ±20° range)
        "use_sde": False,       # generalised state-dependent exploration (temporally correlated noise)
        "sde_sample_freq": -1,
        "ortho_init": True,
    },
}
_ENV_KEYS = ("n_stack", "stride", "features", "action_repeat", "cost", "p_wide", "wide_p_dps", "episode_s", "normalize_reward",
             "warm_start", "warm_start_log_std", "reward_scale", "success_bonus", "n_envs")
_POLICY_KEYS = ("net_arch", "log_std_init", "activation", "ortho_init")
_ACTIVATIONS = ("tanh", "relu")

#: Observation scale per observation name (SI/rad): the departure limits, the deflection limit,
#: 0.25 for a lag state (its static value near the departure limit is 0.16–0.24).
_OBS_SCALE = {"beta": math.radians(DEPARTURE["beta_deg"]), "p": math.radians(DEPARTURE["p_dps"]),
              "r": math.radians(DEPARTURE["r_dps"]), "phi": math.radians(DEPARTURE["phi_deg"]),
              "delta_t": math.radians(20.0), "delta_a": math.radians(20.0)}
_LAG_SCALE = 0.25
_DEP_RAD = np.array([_OBS_SCALE[s] for s in ("beta", "p", "r", "phi")])
_C_MAX = REWARD["departure_penalty"]  # the cost bracket's largest value inside the limits


def obs_scale(observation_names) -> np.ndarray:
    """Fixed scales of the observation entries (rad, rad/s; 1 at a state's departure limit)."""
    return np.array([_OBS_SCALE.get(n, _LAG_SCALE) for n in observation_names])


# ============================================================================ observation
class ObsProcessor:
    """Scaled observations with a per-row history of ``n_stack`` samples, ``stride`` apart.

    Parameters
    ----------
    observation_names : sequence of str
        The env's observation entries (``env.unwrapped.observation_names``).
    n_stack : int
        Number of samples in the feature vector (≥ 1), newest first.
    stride : int
        Control periods between the stacked samples (≥ 1).
    features : {"stack", "diff"}
        ``"stack"``: ``(z_t, z_{t−s}, z_{t−2s}, …)`` with z the scaled observation and s the
        stride. ``"diff"``: ``(z_t, (z_t − z_{t−s})/(s dt), (z_{t−s} − z_{t−2s})/(s dt), …)``,
        the same information with the rates of change (1/s) spelled out, so that the network
        need not find differences of nearly equal inputs (the roll acceleration, which carries
        the unmeasured vortex-lag moment, is a difference of 10⁻³ of the scaled p).
    dt : float
        Period between two samples of the history, s: the decision period (for ``"diff"``).
    action_repeat : int
        Control periods per decision of the policy that uses this processor (bookkeeping for
        :class:`RLPolicy`: the history holds one sample per decision).

    Notes
    -----
    Features have shape ``(N, n_stack · obs_dim)``, newest first. At an episode start the
    history is filled with that first observation (as if the aircraft had been there for a
    while; rates 0).
    """

    def __init__(self, observation_names, n_stack: int = 1, stride: int = 1, features: str = "stack",
                 dt: float = 0.02, action_repeat: int = 1):
        if features not in ("stack", "diff"):
            raise ValueError(f"features = {features!r}; allowed: 'stack', 'diff'")
        if not (isinstance(action_repeat, (int, np.integer)) and action_repeat >= 1):
            raise ValueError(f"action_repeat = {action_repeat!r} must be an integer >= 1")
        self.mode, self.dt, self.action_repeat = features, float(dt), int(action_repeat)
        if not (isinstance(n_stack, (int, np.integer)) and n_stack >= 1):
            raise ValueError(f"n_stack = {n_stack!r} must be an integer >= 1")
        if not (isinstance(stride, (int, np.integer)) and stride >= 1):
            raise ValueError(f"stride = {stride!r} must be an integer >= 1")
        self.observation_names = tuple(observation_names)
        self.n_stack, self.stride = int(n_stack), int(stride)
        self.scale = obs_scale(self.observation_names)
        self.obs_dim = len(self.observation_names)
        self.length = (self.n_stack - 1) * self.stride + 1  # samples kept
        self._pick = np.arange(self.length - 1, -1, -self.stride)  # newest first
        self.hist = None  # (N, length, obs_dim), oldest first

    @property
    def feature_dim(self) -> int:
        return self.n_stack * self.obs_dim

    def reset(self, obs: np.ndarray) -> np.ndarray:
        """Start every row from ``obs`` (N, obs_dim); returns the features (N, feature_dim)."""
        z = self._scaled(obs)
        self.hist = np.repeat(z[:, None, :], self.length, axis=1)
        return self.features()

    def push(self, obs: np.ndarray, episode_start=None, rows=None) -> np.ndarray:
        """Append ``obs`` (N, obs_dim) to the rows selected by the bool mask ``rows`` (default all);
        rows with ``episode_start`` restart. Returns the features of every row."""
        z = self._scaled(obs)
        if self.hist is None or self.hist.shape[0] != len(z):
            return self.reset(obs)
        if rows is None:
            if self.length > 1:
                self.hist[:, :-1] = self.hist[:, 1:]
            self.hist[:, -1] = z
        elif np.any(rows):
            h = self.hist[rows]
            if self.length > 1:
                h[:, :-1] = h[:, 1:]
            h[:, -1] = z[rows]
            self.hist[rows] = h
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=bool).reshape(-1)
            if es.any():
                self.hist[es] = z[es, None, :]
        return self.features()

    def features(self) -> np.ndarray:
        h = self.hist[:, self._pick]  # (N, n_stack, obs_dim), newest first
        if self.mode == "diff" and self.n_stack > 1:
            h = np.concatenate((h[:, :1], (h[:, :-1] - h[:, 1:]) / (self.stride * self.dt)), axis=1)
        return h.reshape(len(h), -1).astype(np.float32)

    def _scaled(self, obs):
        z = np.asarray(obs, dtype=float)
        if z.ndim != 2 or z.shape[1] != self.obs_dim:
            raise ValueError(f"observations must have shape (N, {self.obs_dim}) {self.observation_names}, "
                             f"got {z.shape}")
        return z / self.scale

    def config(self) -> dict:
        return {"observation_names": list(self.observation_names), "n_stack": self.n_stack,
                "stride": self.stride, "features": self.mode, "dt": self.dt, "action_repeat": self.action_repeat,
                "obs_scale": self.scale.tolist()}

    @classmethod
    def from_config(cls, cfg: dict) -> "ObsProcessor":
        """The processor of a :meth:`config` dict (as saved in a policy's JSON)."""
        return cls(cfg["observation_names"], cfg["n_stack"], cfg["stride"], cfg.get("features", "stack"),
                   cfg.get("dt", 0.02), cfg.get("action_repeat", 1))


# ============================================================================ training env
def sample_train_starts(rng: np.random.Generator, n_rows: int, state_names, p_wide=None,
                        wide_p_dps=None) -> np.ndarray:
    """Start states for training (:data:`TRAIN_START`; ``p_wide`` overrides its share of wide
    starts, ``wide_p_dps`` the roll-rate half-width of the wide box), (N, n) in SI/rad."""
    x = sample_initial_states(rng, n_rows, state_names)
    p_wide = TRAIN_START["p_wide"] if p_wide is None else p_wide
    wide = rng.random(n_rows) < p_wide
    if wide.any():
        w = TRAIN_START["wide"]
        half = np.radians([w["beta_deg"], w["p_dps"] if wide_p_dps is None else wide_p_dps, w["r_dps"],
                           w["phi_deg"]])
        x[wide, :4] = rng.uniform(-half, half, (int(wide.sum()), 4))
    return x


class TrainEnv(gym.Wrapper):
    """``HighAlphaLatDir-v0`` as the agents are trained on it (settings in :data:`HYPERPARAMS`).

    * starts from :func:`sample_train_starts` (the env's START half the time, the (β, p)
      slice box the other half);
    * observations through an :class:`ObsProcessor` (scaled, ``n_stack`` samples);
    * the training reward ``reward_scale · (−c + success_bonus · [in RECOVERY box])`` per step,
      with c the env's cost bracket (``cost="env"``, recovered from the env reward:
      c = −(30 s/dt)·r) or its L1 form (``cost="l1"``: Σ|x_i|/limit_i over β, p, r, φ plus
      0.1 Σ|δ|/20°, which keeps a gradient near the recovery box, where the quadratic one
      vanishes: at β = 1° it is 0.04 against 0.0016), and at
      departure ``−reward_scale · c_max / (1 − gamma)``: the discounted value of sitting at
      the limits for ever, the discounted analogue of the env's own departure penalty.

    Parameters
    ----------
    model : str
        Aerodynamic model of the env.
    alpha0 : float
        Trim angle of attack, deg.
    gamma : float
        The agent's discount factor (sets the departure penalty).
    n_stack, stride, episode_s, reward_scale, success_bonus
        See :data:`HYPERPARAMS`.
    """

    def __init__(self, model="unsteady", alpha0=40.0, gamma=0.99, n_stack=4, stride=1, features="stack",
                 action_repeat=1, cost="env", p_wide=0.5, wide_p_dps=60.0, episode_s=15.0, reward_scale=0.1, success_bonus=1.0,
                 observe="measured"):
        if cost not in ("env", "l1"):
            raise ValueError(f"cost = {cost!r}; allowed: 'env', 'l1'")
        import highalpha_env  # noqa: F401  (registers the env)
        env = gym.make("HighAlphaLatDir-v0", model=model, alpha0=alpha0, observe=observe,
                       max_episode_steps=round(episode_s / 0.02))
        super().__init__(env)
        u = env.unwrapped
        self.proc = ObsProcessor(u.observation_names, n_stack, stride, features, u.dt * action_repeat,
                                 action_repeat)
        self.repeat, self.cost, self.p_wide, self.wide_p_dps = int(action_repeat), cost, float(p_wide), wide_p_dps
        self._inv_lim = 1.0 / np.concatenate((_DEP_RAD, np.full(2, math.radians(20.0) / REWARD["control"])))
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (self.proc.feature_dim,), dtype=np.float32)
        self.k_cost = EPISODE_S / u.dt
        self.reward_scale, self.success_bonus = float(reward_scale), float(success_bonus)
        self.penalty = self.reward_scale * _C_MAX / (1.0 - gamma)

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            super().reset(seed=seed)  # seed the env's generator, then draw our own start
        if options is None or "x0" not in options:
            x0 = sample_train_starts(self.env.unwrapped.np_random, 1, self.env.unwrapped.state_names,
                                     self.p_wide, self.wide_p_dps)[0]
            options = {**(options or {}), "x0": x0}
        obs, info = self.env.reset(options=options)
        return self.proc.reset(obs[None])[0], info

    def step(self, action):
        r = 0.0
        for _ in range(self.repeat):  # one decision: the action held for action_repeat control periods
            obs, reward, terminated, truncated, info = self.env.step(action)
            if terminated:
                r -= self.penalty
                break
            if self.cost == "env":
                c = -self.k_cost * reward
            else:
                c = float(np.abs(np.concatenate((info["state"][:4], np.radians(info["actuators_deg"])))) @ self._inv_lim)
            box = bool(in_recovery_box(info["state"][None])[0])
            r += self.reward_scale * (-c + self.success_bonus * box)
            if truncated:
                break
        return self.proc.push(obs[None])[0], r, terminated, truncated, info


# ============================================================================ policy
class RLPolicy:
    """A trained SB3 model behind the SB3 ``predict`` interface on raw env observations.

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
    processor : ObsProcessor
        Observation scaling and history (its config is saved in the JSON beside the zip).
    name : str
    meta : dict, optional
        The JSON beside the zip (training command, evaluation figures).
    """

    def __init__(self, model, processor: ObsProcessor, name: str = "rl", meta: dict | None = None):
        self.model, self.proc, self.name, self.meta = model, processor, name, meta or {}
        self._count = self._last = None
        self.act_dim = int(np.prod(model.action_space.shape))
        if model.observation_space.shape != (processor.feature_dim,):
            raise ValueError(f"the model expects observations of shape {model.observation_space.shape}, "
                             f"the processor gives ({processor.feature_dim},) ({processor.n_stack} x "
                             f"{processor.observation_names})")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Actions in [-1, 1] for raw observations (obs_dim,) or (N, obs_dim) (rad, rad/s).

        Parameters
        ----------
        observation : array (obs_dim,) or (N, obs_dim)
            The env's physical observation(s), in ``processor.observation_names`` order, one
            call per control period.
        state : ignored
            The history is kept inside (per row); ``None`` is returned as the state.
        episode_start : (N,) bool array, optional
            Rows whose history restarts from this observation. A first call, a change of
            N, or :meth:`reset` restarts every row.
        deterministic : bool

        Returns
        -------
        action : float32 array (act_dim,) or (N, act_dim)
            With ``action_repeat`` k > 1 a row decides at its restart and every k-th call
            after it, and repeats its last action in between (as in training).
        state : None
        """
        import torch
        obs = np.atleast_2d(np.asarray(observation, dtype=float))
        single = np.ndim(observation) == 1
        N, k = len(obs), self.proc.action_repeat
        if self.proc.hist is None or self.proc.hist.shape[0] != N or self._count is None:
            self.proc.reset(obs)
            self._count = np.zeros(N, dtype=np.int64)
            self._last = np.zeros((N, self.act_dim), dtype=np.float32)
            decide = np.ones(N, dtype=bool)
        else:
            es = np.zeros(N, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(-1)
            self._count[es] = 0
            decide = self._count % k == 0
            self.proc.push(obs, es, rows=None if decide.all() else decide)
        if decide.any():
            feats = self.proc.features()
            if not decide.all():
                feats = feats[decide]
            # the policy network directly (SB3's predict adds ~0.3 ms of checks per call); PPO's
            # Gaussian mean is clipped to the action box as SB3's predict does, SAC's is tanh-squashed
            with torch.no_grad():
                act = self.model.policy._predict(torch.as_tensor(feats), deterministic=deterministic).numpy()
            self._last[decide] = np.clip(act.astype(np.float32).reshape(len(feats), self.act_dim), -1.0, 1.0)
        self._count += 1
        act = self._last.copy()
        return (act[0] if single else act), None

    def reset(self):
        """Forget every row's history (the next call restarts all rows)."""
        self.proc.hist = None
        self._count = None


def _sb3_class(algo: str):
    from stable_baselines3 import PPO, SAC
    return {"sac": SAC, "ppo": PPO}[algo]


def load_policy(path, meta_path=None, observation_names=None, name=None) -> RLPolicy:
    """Load an SB3 zip as an :class:`RLPolicy`.

    Parameters
    ----------
    path : str or Path
        The ``.zip`` written by :func:`train` (or any SAC/PPO zip).
    meta_path : str or Path, optional
        Its JSON (default: the zip's path with ``.json``). Without a JSON the model must
        take the env's raw observations: ``observation_names`` (default: the measured
        observation of HighAlphaLatDir-v0) with no scaling and no history.
    observation_names : sequence of str, optional
        For a zip without JSON.
    name : str, optional
        Display name (default: the file stem).

    Raises
    ------
    FileNotFoundError
        No zip at ``path``.
    ValueError
        The zip is not a SAC or PPO model, or its observation size does not fit.
    """
    import torch
    torch.set_num_threads(1)  # small nets: threads cost more than they give on the shared cores
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no SB3 model at {path}")
    meta_path = Path(meta_path) if meta_path is not None else path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    pol = meta.get("policy")
    algos = [meta["algo"]] if "algo" in meta else list(ALGOS)
    model, errors = None, []
    for algo in algos:
        try:
            model = _sb3_class(algo).load(path, device="cpu")
            break
        except Exception as e:  # noqa: BLE001 - report every attempt
            errors.append(f"{algo}: {type(e).__name__}: {e}")
    if model is None:
        raise ValueError(f"{path} is not a loadable SAC or PPO model ({'; '.join(errors)})")
    if pol is not None:
        proc = ObsProcessor.from_config(pol)
        if not np.allclose(proc.scale, pol["obs_scale"]):
            raise ValueError(f"{meta_path}: obs_scale {pol['obs_scale']} differs from this version's "
                             f"{proc.scale.tolist()}")
    else:
        names = observation_names or ("beta", "p", "r", "phi", "delta_t", "delta_a")
        proc = ObsProcessor(names, 1, 1)
        proc.scale = np.ones(len(names))
        if model.observation_space.shape != (len(names),):
            raise ValueError(f"{path} has no JSON beside it and expects observations of shape "
                             f"{model.observation_space.shape}, but the env observes ({len(names)},) {names}; "
                             f"write {meta_path.name} with a 'policy' block (see agents/rl.py)")
    return RLPolicy(model, proc, name or path.stem, meta)


def pretrained_path(algo: str, model: str, alpha0: float = 40.0) -> Path:
    """Path of the shipped policy for (algo, model, α0); raises if none is shipped."""
    p = PRETRAINED_DIR / f"{algo}_{model}_a{alpha0:g}.zip"
    if not p.is_file():
        have = sorted(q.stem for q in PRETRAINED_DIR.glob("*.zip"))
        raise FileNotFoundError(f"no shipped {algo} policy for the {model} model at alpha0 = {alpha0:g} deg "
                                f"({p.name}); shipped: {', '.join(have) or 'none'}. Train one with "
                                f"`python train.py --algo {algo} --model {model} --alpha0 {alpha0:g}` "
                                "and pass its zip by path")
    return p


# ============================================================================ evaluation
def eval_initial_states(state_names, version: int = EVAL_SET_VERSION) -> np.ndarray:
    """The fixed evaluation set (:data:`EVAL_SET`), (N, n) in SI/rad: random starts, then the grid."""
    if version != EVAL_SET_VERSION:
        raise ValueError(f"evaluation set version {version} unknown; this code has {EVAL_SET_VERSION}")
    from highalpha_env.analysis.regions import Slice
    rnd = sample_initial_states(np.random.default_rng(EVAL_SET["seed"]), EVAL_SET["random"], state_names)
    sl = Slice.make("beta,p", EVAL_SET["bounds"], EVAL_SET["grid"], state_names)
    return np.vstack([rnd, sl.points(state_names)])


def fly(policy, core: BatchedLatDir, x0: np.ndarray, duration_s: float = EPISODE_S) -> dict:
    """Fly ``policy`` from every row of ``x0`` at once (noise-free unless ``core`` has noise).

    Parameters
    ----------
    policy : object with SB3 ``predict``
        Called once per control period on the whole batch, ``episode_start`` true at t = 0.
    core : BatchedLatDir
    x0 : (N, n) array
        Initial states, SI/rad.
    duration_s : float
        Flight time, s.

    Returns
    -------
    dict of (N,) arrays
        ``success`` (RECOVERY criterion at the end), ``recovery_time_s`` (inf if not),
        ``departed``, ``rms_deflection_deg`` (RMS of the applied δ_t, δ_a over the flight
        until departure, deg) and ``travel_deg`` (total actuator travel Σ|Δδ| of both inputs, deg).
    """
    N = len(x0)
    obs = core.reset(np.asarray(x0, dtype=float))
    if hasattr(policy, "reset"):
        policy.reset()
    start = np.ones(N, dtype=bool)
    sq = np.zeros(N)
    travel = np.zeros(N)
    live_steps = np.zeros(N)
    d_prev = core.delta.copy()
    done = core.done.copy()
    info = {"is_success": np.zeros(N, bool), "recovery_time_s": np.full(N, np.inf)}
    for _ in range(round(duration_s / core.dt)):
        act, _ = policy.predict(obs, state=None, episode_start=start, deterministic=True)
        start[:] = False
        obs, _, term, _, info = core.step(np.asarray(act, dtype=float).reshape(N, core.act_dim))
        live = ~done
        d = core.delta
        sq += live * np.sum(d * d, axis=1)
        travel += live * np.sum(np.abs(d - d_prev), axis=1)
        live_steps += live
        d_prev, done = d.copy(), term.copy()
    return {"success": info["is_success"].copy(), "recovery_time_s": info["recovery_time_s"].copy(),
            "departed": done,
            "rms_deflection_deg": np.degrees(np.sqrt(sq / np.maximum(2 * live_steps, 1))),
            "travel_deg": np.degrees(travel)}


def summarize(res: dict) -> dict:
    """Success rate, mean recovery time (s, of the recovered rows) and effort figures of :func:`fly`."""
    ok = res["success"]
    return {"success_rate": float(ok.mean()),
            "mean_recovery_s": float(res["recovery_time_s"][ok].mean()) if ok.any() else None,
            "departure_rate": float(res["departed"].mean()),
            "rms_deflection_deg": float(res["rms_deflection_deg"].mean()),
            "travel_deg": float(res["travel_deg"].mean())}


def evaluate_on_eval_set(policy, core: BatchedLatDir) -> dict:
    """Figures on the fixed evaluation set: random starts, slice grid, and both together."""
    x0 = eval_initial_states(core.state_names)
    res = fly(policy, core, x0)
    n = EVAL_SET["random"]
    parts = {"all": slice(None), "random": slice(0, n), "grid": slice(n, None)}
    return {k: summarize({q: v[s] for q, v in res.items()}) for k, s in parts.items()}


def _make_callback(core, out: Path, eval_freq: int, proc_cfg: dict, algo: str, verbose: int):
    from stable_baselines3.common.callbacks import BaseCallback

    class RecoveryEvalCallback(BaseCallback):
        """Every ``eval_freq`` env steps: fly the deterministic policy on the fixed evaluation
        set (:func:`evaluate_on_eval_set`, batched), log its figures, and save the model with
        the best success rate (ties: shorter mean recovery) as ``best.zip``."""

        def __init__(self):
            super().__init__(verbose)
            self.history, self.best, self._next = [], None, eval_freq

        def _on_training_start(self) -> None:
            self.evaluate()  # the starting point (after a warm start: the imitation alone)

        def _on_step(self) -> bool:
            if self.num_timesteps >= self._next:
                self._next += eval_freq
                self.evaluate()
            return True

        def _on_training_end(self) -> None:
            if not self.history or self.history[-1]["timesteps"] != self.num_timesteps:
                self.evaluate()

        def evaluate(self):
            proc = ObsProcessor.from_config(proc_cfg)
            figs = evaluate_on_eval_set(RLPolicy(self.model, proc), core)
            a = figs["all"]
            key = (a["success_rate"], -(a["mean_recovery_s"] or 1e9))
            self.history.append({"timesteps": int(self.num_timesteps), **figs})
            for part in ("all", "random", "grid"):
                self.logger.record(f"eval/{part}_success_rate", figs[part]["success_rate"])
            if a["mean_recovery_s"] is not None:
                self.logger.record("eval/mean_recovery_s", a["mean_recovery_s"])
            if self.best is None or key > self.best[0]:
                self.best = (key, int(self.num_timesteps), figs)
                self.model.save(out / "best.zip")
            (out / "evaluations.json").write_text(json.dumps(self.history, indent=1))
            if self.verbose:
                print(f"[{algo} eval] t={self.num_timesteps}: success all {a['success_rate']:.3f} "
                      f"random {figs['random']['success_rate']:.3f} grid {figs['grid']['success_rate']:.3f} "
                      f"recovery {a['mean_recovery_s']}", flush=True)

    return RecoveryEvalCallback()


def library_versions() -> dict:
    import gymnasium
    import stable_baselines3
    import torch
    return {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__}


def hyperparams(algo: str, overrides: dict | None = None) -> dict:
    """A copy of :data:`HYPERPARAMS` ``[algo]`` with ``overrides`` applied (unknown keys raise)."""
    if algo not in HYPERPARAMS:
        raise ValueError(f"unknown algo {algo!r}; allowed: {', '.join(ALGOS)}")
    hp = copy.deepcopy(HYPERPARAMS[algo])
    for k, v in (overrides or {}).items():
        if k not in hp:
            raise ValueError(f"unknown {algo} hyperparameter {k!r}; known: {', '.join(sorted(hp))}")
        hp[k] = v
    return hp


def _rollouts(teacher_name, model, alpha0, proc: ObsProcessor, train_kw: dict, gamma: float, n_rows: int,
              seed: int, student=None, duration_s: float = 15.0):
    """Fly from training starts with a classical teacher labelling every decision point.

    ``student`` None: the teacher flies (behaviour cloning data); else the student
    (:class:`RLPolicy`) flies and the teacher, its estimator fed by the same observations,
    only labels (DAgger data). Returns features, teacher actions, training rewards and the
    rows alive at each decision point, each with a leading decision axis.
    """
    from highalpha_env.analysis.regions_cli import make_policy
    core = BatchedLatDir(model=model, alpha0=alpha0)
    teacher = make_policy(teacher_name, core)
    rng = np.random.default_rng(seed)
    x0 = sample_train_starts(rng, n_rows, core.state_names, train_kw["p_wide"], train_kw.get("wide_p_dps"))
    obs = core.reset(x0)
    teacher.reset()
    if student is not None:
        student.reset()
    k = proc.action_repeat
    feats, acts, rews, alive = [], [], [], []
    proc.reset(obs)
    inv_lim = 1.0 / np.concatenate((_DEP_RAD, np.full(2, math.radians(20.0) / REWARD["control"])))
    done = np.zeros(n_rows, bool)
    start = np.ones(n_rows, bool)
    r_acc = np.zeros(n_rows)
    for j in range(round(duration_s / core.dt)):
        a, _ = teacher.predict(obs, episode_start=start)
        if student is not None:
            a_fly, _ = student.predict(obs, episode_start=start)
        else:
            a_fly = a
        start[:] = False
        if j % k == 0:
            if j > 0:
                rews.append(r_acc.copy())
                r_acc[:] = 0.0
            feats.append(proc.features())
            acts.append(np.asarray(a, np.float32))
            alive.append(~done)
        obs, reward, term, _, info = core.step(np.asarray(a_fly, float))
        x = info["state"]
        if train_kw["cost"] == "env":
            c = -(EPISODE_S / core.dt) * reward
        else:
            c = np.abs(np.concatenate((x[:, :4], core.delta), axis=1)) @ inv_lim
        box = in_recovery_box(x)
        new_dep = term & ~done
        r_acc += np.where(done, 0.0, train_kw["reward_scale"] * (-c + train_kw["success_bonus"] * box))
        r_acc[new_dep] = -train_kw["reward_scale"] * _C_MAX / (1.0 - gamma)
        done = term.copy()
        if (j + 1) % k == 0:
            proc.push(obs)
    rews.append(r_acc.copy())
    return np.array(feats), np.array(acts), np.array(rews), np.array(alive)


def warm_start(agent, teacher: str, model: str, alpha0: float, proc: ObsProcessor, gamma: float, train_kw: dict,
               log_std: float | None, seed: int, n_rows: int = 1000, iterations: int = 4, epochs: int = 10) -> dict:
    """Imitation of a classical teacher (behaviour cloning, then DAgger) into a PPO policy, before PPO.

    Iteration 0: the teacher (``"lqr-bryson"``, ``"lqr"`` or ``"place"``, with its Kalman
    estimator) flies ``n_rows`` training starts for 15 s; at each decision point the student's
    features and the teacher's (saturated) action are a regression sample for the policy
    mean, and the discounted training return from there a sample for the value function.
    Iterations 1…: the student flies, the teacher labels the states the student visits
    (DAgger), and the policy mean is refitted on all samples so far. The action log-std is
    then set to ``log_std``. Returns a summary (samples, losses, the student's success on the
    fixed evaluation set after each iteration).
    """
    import torch
    pol = agent.policy
    opt = torch.optim.Adam(pol.parameters(), lr=1e-3)
    gen = torch.Generator().manual_seed(seed)
    Xs, Ys = [], []
    core = BatchedLatDir(model=model, alpha0=alpha0)
    history = []
    R = VM = None
    for it in range(iterations):
        student = None if it == 0 else RLPolicy(agent, ObsProcessor.from_config(proc.config()))
        feats, acts, rews, alive = _rollouts(teacher, model, alpha0, proc, train_kw, gamma, n_rows,
                                             seed + it, student)
        T = len(feats)
        m = alive.reshape(-1)
        Xs.append(torch.as_tensor(feats.reshape(T * feats.shape[1], -1)[m]))
        Ys.append(torch.as_tensor(acts.reshape(T * acts.shape[1], -1)[m]))
        if it == 0:  # value targets from the teacher's own flights
            ret = np.zeros_like(rews)
            g = np.zeros(rews.shape[1])
            for t in range(T - 1, -1, -1):  # discounted return; nothing after a departure
                nxt = alive[t + 1] if t + 1 < T else np.zeros(rews.shape[1], bool)
                g = rews[t] + gamma * g * nxt
                ret[t] = g
            # the return is cut off at 15 s: fit it only where the cut-off weighs < gamma^50
            vm = (alive & (np.arange(T) < T - 50)[:, None]).reshape(-1)[m]
            R = torch.as_tensor(ret.reshape(-1)[m], dtype=torch.float32)
            VM = torch.as_tensor(vm, dtype=torch.float32)
        X, Y = torch.cat(Xs), torch.cat(Ys)
        n, n0 = len(X), len(R)
        for _ in range(epochs):
            perm = torch.randperm(n, generator=gen)
            for i in range(0, n, 1024):
                idx = perm[i:i + 1024]
                f = pol.extract_features(X[idx], pol.pi_features_extractor)
                lp, lv = pol.mlp_extractor(f)
                loss_pi = ((pol.action_net(lp) - Y[idx]) ** 2).mean()
                loss = loss_pi
                vidx = idx[idx < n0]
                if len(vidx):
                    f = pol.extract_features(X[vidx], pol.pi_features_extractor)
                    _, lv = pol.mlp_extractor(f)
                    w = VM[vidx]
                    loss_v = (w * (pol.value_net(lv).squeeze(-1) - R[vidx]) ** 2).sum() / w.sum().clamp(min=1.0)
                    loss = loss + 0.5 * loss_v
                opt.zero_grad()
                loss.backward()
                opt.step()
        ev = evaluate_on_eval_set(RLPolicy(agent, ObsProcessor.from_config(proc.config())), core)
        history.append({"iteration": it, "samples": int(n), "loss_pi": round(float(loss_pi.detach()), 5),
                        "success_all": ev["all"]["success_rate"], "success_random": ev["random"]["success_rate"]})
    if log_std is not None:
        with torch.no_grad():
            pol.log_std.fill_(float(log_std))
    return {"teacher": teacher, "rows_per_iteration": int(n_rows), "epochs": int(epochs),
            "loss_v": round(float(loss_v.detach()), 4), "log_std": log_std, "iterations": history}


def train(algo: str, model: str = "unsteady", alpha0: float = 40.0, steps: int = 100_000, seed: int = 0,
          out="runs/rl", overrides: dict | None = None, eval_freq: int | None = None,
          progress_bar: bool = True, observe: str = "measured", command: str | None = None,
          verbose: int = 1) -> dict:
    """Train a SAC or PPO stabiliser and write it with its JSON.

    Parameters
    ----------
    algo : {"sac", "ppo"}
    model : {"unsteady", "derivative", "nonlinear"}
    alpha0 : float
        Trim angle of attack, deg.
    steps : int
        Environment steps (> 0), summed over the vectorised envs.
    seed : int
    out : str or Path
        Output directory: ``<algo>_<model>_a<alpha0>.zip`` (the best model of the evaluation
        callback) and ``.json`` beside it, ``last.zip``/``last.json`` (the final weights),
        ``evaluations.json`` (the callback's history), ``tb/`` when tensorboard is installed.
    overrides : dict, optional
        Changes to :data:`HYPERPARAMS` ``[algo]``.
    eval_freq : int, optional
        Env steps between evaluations (default: steps / 10, at least 1000).
    progress_bar : bool
        SB3's progress bar (tqdm + rich).
    observe : {"measured", "full"}
        ``"full"`` gives the agent the lag states (privileged; for the pilot only).
    command : str, optional
        The command line, recorded in the JSON.

    Returns
    -------
    dict
        The JSON written beside the model.
    """
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv
    import torch

    from highalpha_env.aero import MODELS

    hp = hyperparams(algo, overrides)
    if model not in MODELS:
        raise ValueError(f"unknown model {model!r}; allowed: {', '.join(MODELS)}")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps <= 0:
        raise ValueError(f"steps = {steps!r} must be an integer > 0")
    torch.set_num_threads(1)  # 2 cores shared: one per training
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env_kw = {k: hp.pop(k) for k in _ENV_KEYS if k in hp}
    n_envs = env_kw.pop("n_envs")
    norm_reward = env_kw.pop("normalize_reward")
    warm = env_kw.pop("warm_start", None)
    warm_log_std = env_kw.pop("warm_start_log_std", None)
    pol_kw = {k: hp.pop(k) for k in _POLICY_KEYS if k in hp}
    if pol_kw.get("activation") not in _ACTIVATIONS:
        raise ValueError(f"activation = {pol_kw.get('activation')!r}; allowed: {', '.join(_ACTIVATIONS)}")
    pol_kw["activation_fn"] = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[pol_kw.pop("activation")]
    gamma = hp["gamma"]
    venv = make_vec_env(lambda: TrainEnv(model, alpha0, gamma=gamma, observe=observe, **env_kw),
                        n_envs=n_envs, seed=seed, vec_env_cls=DummyVecEnv)
    proc_cfg = _first_proc(venv).config()
    if norm_reward:
        from stable_baselines3.common.vec_env import VecNormalize
        venv = VecNormalize(venv, norm_obs=False, norm_reward=True, gamma=gamma)
    try:
        import tensorboard  # noqa: F401
        tb = str(out / "tb")
    except ImportError:
        tb = None
    agent = _sb3_class(algo)("MlpPolicy", venv, seed=seed, verbose=0, tensorboard_log=tb, device="cpu",
                             policy_kwargs=pol_kw, **hp)
    core = BatchedLatDir(model=model, alpha0=alpha0, observe=observe)
    t0 = time.perf_counter()
    warm_info = None
    if warm is not None:
        warm_info = warm_start(agent, warm, model, alpha0, ObsProcessor.from_config(proc_cfg), gamma,
                               {k: env_kw[k] for k in ("cost", "reward_scale", "success_bonus", "p_wide", "wide_p_dps")},
                               warm_log_std, seed)
        if verbose:
            print(f"[{algo} warm start] {warm_info}", flush=True)
    eval_freq = eval_freq or max(1000, steps // 10)
    cb = _make_callback(core, out, eval_freq, proc_cfg, algo, verbose)
    agent.learn(total_timesteps=int(steps), callback=cb, progress_bar=progress_bar)
    wall = time.perf_counter() - t0
    agent.save(out / "last.zip")
    name = f"{algo}_{model}_a{alpha0:g}"
    best_zip = out / f"{name}.zip"
    (out / "best.zip").replace(best_zip)
    proc = ObsProcessor.from_config(proc_cfg)
    best = RLPolicy(_sb3_class(algo).load(best_zip, device="cpu"), proc, name)
    meta = {
        "algo": algo, "model": model, "alpha0": float(alpha0), "inputs": "tv,aileron", "observe": observe,
        "seed": int(seed), "steps": int(steps), "command": command,
        "wall_time_s": round(wall, 1), "steps_per_s": round(steps / wall, 1),
        "machine": {"cpus": _cpus(), "platform": platform.platform(), "torch_threads": torch.get_num_threads()},
        "versions": library_versions(),
        "hyperparameters": {**hyperparams(algo, overrides)},
        "train_start": TRAIN_START,
        "policy": proc.config(),
        "best_at_timesteps": cb.best[1],
        "warm_start": warm_info,
        "evaluation": {"eval_set_version": EVAL_SET_VERSION, "eval_set": EVAL_SET,
                       **evaluate_on_eval_set(best, core)},
    }
    best_zip.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
    last_meta = {**meta, "evaluation": {"eval_set_version": EVAL_SET_VERSION,
                                        **evaluate_on_eval_set(RLPolicy(agent, proc), core)}}
    (out / "last.json").write_text(json.dumps(last_meta, indent=2) + "\n")
    return meta


def _first_proc(venv) -> ObsProcessor:
    env = venv.envs[0]
    while not isinstance(env, TrainEnv):
        env = env.env
    return env.proc


def _cpus():
    import os
    return os.cpu_count()
