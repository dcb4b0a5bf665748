"""Every setting of the RL agents in one place: hyperparameters, training starts, the evaluation set."""

from __future__ import annotations

import copy

ALGOS = ("sac", "ppo")

#: Version of :func:`agents.rl.evaluation.eval_initial_states`. Bump it when the set changes:
#: figures in the JSON of a shipped policy are only comparable between equal versions.
EVAL_SET_VERSION = 1
#: The fixed evaluation set (model selection during training): ``random`` starts from the
#: env's START distribution with ``seed``, plus the ``grid`` × ``grid`` lattice of the (β, p)
#: slice over ``bounds`` (deg, deg/s; r, φ, lag states 0), at a coarse resolution.
EVAL_SET = {"random": 100, "seed": 20261213, "grid": 11, "bounds": ((-25.0, 25.0), (-60.0, 60.0))}
#: Lattice (per axis) of the learning curves' task attraction over eval.py's (β, p) slice (its
#: bounds: the departure envelope); 15² = 225 flights, ~1/7 of eval.py's 41².
COARSE_LATTICE = 15
#: A held-out test set for the shipped policies: START starts with a seed the training never
#: saw (the evaluation set above selected ``best.zip``, so its figures are optimistic).
HOLDOUT_SET = {"random": 200, "seed": 7031}

#: The wide training box (deg, deg/s) except its roll-rate half-width, which is the
#: hyperparameter ``wide_p_dps``; the share of wide starts is the hyperparameter ``p_wide``.
#: |β| ≤ 24°, |r|, |φ| ≤ 10: the (β, p) slice the attraction maps cover, r and φ a little off zero.
TRAIN_WIDE_BOX = {"beta_deg": 24.0, "r_dps": 10.0, "phi_deg": 10.0}

_COMMON = {
    # --- observation (env side) ---------------------------------------------------------
    "estimator": "kalman",  # None: samples are observations; "kalman": lqr-bryson's estimate x̂ and δ (pilots)
    "n_stack": 1,        # samples in the history (1: the estimator is the memory); 4 with estimator=None
    "stride": 1,         # decisions between stacked samples
    "features": "diff",  # "stack": the samples themselves; "diff": newest sample + rates of change
    "action_repeat": 5,  # control periods per decision: the policy decides at 10 Hz, the env runs at 50 Hz
    "normalize_obs": True,  # SB3 VecNormalize on the features (the lag estimates are ~0.01: pilots); its
                            # statistics at the selected model ship in the policy JSON ("feature_norm")
    # --- training task (env side) -------------------------------------------------------
    "cost": "l1",        # "env": the env's quadratic bracket; "l1": Σ|x_i|/limit_i + 0.1 Σ|δ|/δ_max (task.py)
    "reward_scale": 0.1,  # r_train = reward_scale · (−c + bonus·[in box]) per control period
    "success_bonus": 1.0,  # per control period inside the RECOVERY box, in units of c (a state at its limit = 1)
    "action_rate_cost": 0.0,  # w_Δ: reward_scale · w_Δ · Σ|a(t) − a(t−1)| per decision (action units, a(−1) = 0):
                              # the smoothness regulariser of task.TrainingReward; 0: off (the shipped recipes)
    # departure: −reward_scale · k · c_max / (1 − γ), the discounted cost of sitting at the limits for ever
    "p_wide": 0.25,      # share of training starts from the wide box (TRAIN_WIDE_BOX; the rest: START)
    "wide_p_dps": 60.0,  # roll-rate half-width of the wide box, deg/s (the slice spans ±120)
    "converge_share": 0.0,  # share of the rows started uniformly in the convergence figures' (β, p) window
                            # (developed sideslip) and flown without the departure envelope (task.TrainVecEnv)
    "episode_s": 15.0,   # training episode length, s (eval flights are 30 s); truncation is bootstrapped
    "normalize_reward": False,  # SB3 VecNormalize on the reward (training-time; nothing to ship)
    # --- plants trained on (env side; agents.rl.task.TrainVecEnv, docs/model_wrong.md) ---
    "groups": 1,         # cores the n_envs rows are split into, each its own plant draw (a divisor of n_envs)
    "redraw_every": 300,  # decisions between a group's plant draws (30 s: two episodes); a draw truncates its rows
    "randomize": None,   # domain randomisation of the plant: None, "params", "suite" or a spec (task.randomize_spec);
                         # the policy's estimator stays the nominal one
    "alpha_range": None,  # [lo, hi] deg: each draw's alpha0 uniform in it, alpha0 a feature (a policy scheduled over alpha0)
    # --- CAPS-style smoothness regularisation of the actor (agents.rl.smoothness; 0: off) ---
    # (SAC's weights; PPO overrides them with 0.1 each, HYPERPARAMS["ppo"])
    # 0.3 each: PPO travel 1632° -> 53° in 30 s (lqr-bryson 51°) at success 1.00; 1.0 each
    # over-smooths (success 0.39); an action-rate cost in the reward alone (w_Δ 0.5) does not
    # smooth (1764°) (docs/learning_curves/README.md pilots, 1/3-length runs)
    "caps_temporal": 0.3,  # λ_T of E‖μ(s_t) − μ(s_t+1)‖ (action units) added to the actor loss
    "caps_spatial": 0.3,   # λ_S of E‖μ(s) − μ(s + σ ε)‖, ε ~ N(0, I) in normalised feature units
    "caps_sigma": 0.05,    # σ of the spatial draw
    "caps_trim": 0.3,      # λ_0 of ‖μ(trim)‖: no command at trim (the convergence criterion's ball)
    "net_arch": [64, 64],
    "activation": "relu",
}

#: Hyperparameters, one dict per algorithm. Keys of ``_COMMON`` configure the environment
#: side (observation, decision rate, training task); ``n_envs`` the rows of the batched SB3
#: VecEnv (:class:`~agents.rl.task.TrainVecEnv`); every other key goes to the SB3 constructor
#: unchanged. SB3's timesteps (``--steps``) count decisions summed over rows: env control
#: periods = steps · action_repeat. Each choice is justified by a pilot (docs/controllers.md, docs/learning_curves/README.md).
HYPERPARAMS = {
    "sac": {
        **_COMMON,
        # many rows, few gradient steps per decision: a gradient step (batch 512, [64, 64]) costs
        # ~12 ms on one core, 32 rows of the batched env ~1 ms, so wall time goes to the updates
        # and the rows buy fresh, decorrelated data for free (pilots s1-s3, docs/controllers.md)
        "n_envs": 32,
        "learning_rate": 1e-3,  # 3e-4 had only 0.38 success at 150 k decisions (s2); 1e-3: 0.96 at 200 k (s3)
        "buffer_size": 1_000_000,  # every decision of a 300 k run is kept
        "learning_starts": 2_000,  # decisions of uniform random actions first (63 per row)
        "batch_size": 512,
        "gamma": 0.99,          # per decision (0.1 s): a 10 s horizon, as PPO
        "tau": 0.005,
        "train_freq": 1,        # vector steps (of n_envs decisions) between updates ...
        "gradient_steps": 4,    # ... and gradient steps per update: 0.125 per decision
        "ent_coef": "auto_0.02",  # auto-tuned from 0.02: from SB3's 1.0 the entropy bonus (~2 per decision)
                                  # outweighs the cost (~0.25 per decision) for ~10 k gradient steps (s1)
        "target_entropy": "auto",  # SB3's −dim(action) = −2
        "use_sde": False,       # generalised state-dependent exploration
        "sde_sample_freq": -1,
    },
    "ppo": {
        **_COMMON,
        # PPO's own training starts and smoothness weights (SAC keeps _COMMON's): the START draws are
        # recovered early, so the task attraction is learnt on the wide starts alone; p_wide 0.25 -> 0.5
        # and CAPS 0.3 -> 0.1 (our reading, not tested: PPO's loss is advantage-normalised, so a CAPS
        # weight weighs more against it than against SAC's) took seed 0 at 1/3 length from 1.03 to 1.07 (p_wide), 1.11 (CAPS) and 1.15 (both) x
        # lqr-bryson's task attraction, travel ~1.1 x (pilots pw50, caps01, pw50_caps01; p_wide 0.75:
        # 1.03, it learns the START draws later: docs/results/rl_pilots_unsteady_a40.json)
        "p_wide": 0.5,
        "caps_temporal": 0.1,
        "caps_spatial": 0.1,
        "caps_trim": 0.1,
        "n_envs": 64,           # rows of one batched core: 4096 decisions per update
        "warm_start": None,     # None: from scratch; or a classical teacher to imitate first (needs estimator=None)
        "warm_start_log_std": -1.5,  # action log-std after a warm start (std 0.22 of the ±20° range)
        "learning_rate": 3e-4,
        "n_steps": 64,          # per row
        "batch_size": 256,      # 16 minibatches x 10 epochs per update
        "n_epochs": 10,
        "gamma": 0.99,          # per decision: a 10 s horizon
        "gae_lambda": 0.95,
        "clip_range": 0.2,
        "ent_coef": 0.01,       # entropy bonus: without it the action std collapsed (0.37 -> 0.05 at 1 M) and
                                # seeds 1, 2 stalled at 0.83 / 0.89 success on the evaluation starts; with it
                                # seed 1 reached 0.98 at 1 M, seed 2 only by 2 M (pilots p9, p10, docs/controllers.md)
        "log_std_init": -1.0,   # initial action std 0.37 of the ±20° range
        "use_sde": False,       # generalised state-dependent exploration (temporally correlated noise)
        "sde_sample_freq": -1,
        "ortho_init": True,
    },
}
HYPERPARAMS["ppo"]["normalize_reward"] = True  # PPO's value targets: the departure penalty is −210 (pilots)
#: Keys that configure the environment side / the SB3 policy network rather than the algorithm.
ENV_KEYS = ("n_stack", "stride", "features", "estimator", "action_repeat", "cost", "p_wide", "wide_p_dps", "episode_s",
            "normalize_reward", "normalize_obs", "warm_start", "warm_start_log_std", "reward_scale", "success_bonus", "action_rate_cost", "n_envs",
            "converge_share",
            "groups", "redraw_every", "randomize", "alpha_range")
POLICY_KEYS = ("net_arch", "log_std_init", "activation", "ortho_init")
ACTIVATIONS = ("tanh", "relu")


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


def check_recorded_hyperparams(algo: str, recorded: dict, where: str) -> None:
    """Raise if a policy's JSON lacks a hyperparameter this code reads for ``algo``.

    A missing key is never defaulted: a default would silently describe a policy by today's
    settings instead of those it was trained with.
    """
    missing = sorted(set(HYPERPARAMS[algo]) - set(recorded))
    if missing:
        raise ValueError(f"{where}: the 'hyperparameters' block lacks {', '.join(missing)}; a policy's JSON "
                         f"must record every {algo} hyperparameter (agents.rl.config.HYPERPARAMS)")
