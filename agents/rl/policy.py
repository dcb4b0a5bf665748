"""A trained SB3 model behind the SB3 ``predict`` interface on the env's raw observations."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .config import ALGOS, check_recorded_hyperparams
from .features import ObsProcessor, alpha0_feature_value, kalman_estimator_config

#: Hyperparameters added after policies were shipped, with the value that describes a policy
#: whose JSON was written before the key existed (the option did not exist then: one core, no
#: randomisation, one α0). Only these may be absent from a JSON; every other key is required.
ADDED_HYPERPARAMS = {"groups": 1, "redraw_every": None, "randomize": None, "alpha_range": None}

PRETRAINED_DIR = Path(__file__).resolve().parents[1] / "pretrained"
#: Observation of ``HighAlphaLatDir-v0`` with ``observe="measured"`` (for a zip without JSON).
MEASURED = ("beta", "p", "r", "phi", "delta_t", "delta_a")


class RLPolicy:
    """A trained SB3 model as an SB3-style policy on raw env observations (rad, rad/s).

    Parameters
    ----------
    model : stable_baselines3 BaseAlgorithm
    processor : ObsProcessor
        Observation scaling and history (its config is saved in the JSON beside the zip).
    name : str
    meta : dict, optional
        The JSON beside the zip (training command, evaluation figures).

    Notes
    -----
    Memory follows SB3's recurrent-policy convention: :meth:`predict` returns the state
    ``(history (N, L, obs_dim), decisions-since-restart (N,), held action (N, act_dim),
    estimator memory (None, or (x̂ (N, n), (δ, y) (N, 6)) when the processor has an estimator))`` and
    takes it back as ``state``; ``state=None`` starts every row, ``episode_start`` restarts
    rows. The object keeps nothing between calls, so one policy can fly any number of
    independent batches. The scaling and the history are applied inside; with
    ``action_repeat`` k > 1 a row decides at its restart and every k-th call after it and
    holds its last action in between (as in training).
    """

    def __init__(self, model, processor: ObsProcessor, name: str = "rl", meta: dict | None = None):
        self.model, self.proc, self.name, self.meta = model, processor, name, meta or {}
        self.act_dim = int(np.prod(model.action_space.shape))
        if model.observation_space.shape != (processor.feature_dim,):
            raise ValueError(f"the model expects observations of shape {model.observation_space.shape}, "
                             f"the processor gives ({processor.feature_dim},) ({processor.n_stack} x "
                             f"{processor.observation_names})")

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Actions in [-1, 1] for raw observations (obs_dim,) or (N, obs_dim).

        Parameters
        ----------
        observation : array (obs_dim,) or (N, obs_dim)
            The env's physical observation(s), in ``processor.observation_names`` order, one
            call per control period.
        state : tuple or None
            What the previous call returned (class Notes); None starts every row.
        episode_start : (N,) bool array, optional
            Rows whose history restarts from this observation.
        deterministic : bool

        Returns
        -------
        action : float32 array (act_dim,) or (N, act_dim)
        state : tuple
        """
        import torch
        obs = np.atleast_2d(np.asarray(observation, dtype=float))
        single = np.ndim(observation) == 1
        N, k = len(obs), self.proc.action_repeat
        if state is None:
            est = self.proc.estimator_start(obs)
            hist = self.proc.start(self.proc.sample(obs, est))
            count = np.zeros(N, dtype=np.int64)
            last = np.zeros((N, self.act_dim), dtype=np.float32)
            decide = np.ones(N, dtype=bool)
        else:
            hist, count, last, est = state
            if len(count) != N:
                raise ValueError(f"state holds {len(count)} rows, the observation {N}: pass the state this "
                                 "policy returned for the same batch, or None to start")
            count, last = count.copy(), last.copy()
            es = np.zeros(N, bool) if episode_start is None else np.asarray(episode_start, bool).reshape(-1)
            count[es] = 0
            decide = count % k == 0
            # the estimator (if any) runs every control period, the history takes a sample per decision
            est = self.proc.estimator_advance(est, obs, es)
            hist = self.proc.advance(hist, self.proc.sample(obs, est), es, rows=None if decide.all() else decide)
        if decide.any():
            feats = self.proc.features_of(hist)
            if not decide.all():
                feats = feats[decide]
            # the policy network directly (SB3's predict adds ~0.3 ms of checks per call); PPO's
            # Gaussian mean is clipped to the action box as SB3's predict does, SAC's is tanh-squashed
            with torch.no_grad():
                act = self.model.policy._predict(torch.as_tensor(feats), deterministic=deterministic).numpy()
            last[decide] = np.clip(act.astype(np.float32).reshape(len(feats), self.act_dim), -1.0, 1.0)
        act = last.copy()
        return (act[0] if single else act), (hist, count + 1, last, est)


def sb3_class(algo: str):
    """The SB3 algorithm class of ``algo`` (``"sac"`` or ``"ppo"``)."""
    from stable_baselines3 import PPO, SAC
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; allowed: {', '.join(ALGOS)}")
    return {"sac": SAC, "ppo": PPO}[algo]


def config_at_alpha0(cfg: dict, alpha0: float, model: str, observe: str = "measured", where: str = "policy") -> dict:
    """The processor config of a policy scheduled over α0 (:func:`~agents.rl.features.scheduled_form`)
    at the α0 it flies: the α0 feature, and the estimator designed on the nominal ``model`` at
    that α0 (as in training, where each group's estimator is the nominal plant's at its α0).

    Raises
    ------
    ValueError
        α0 outside the range the policy was trained over.
    """
    from highalpha_env.rollout import make_core
    af = cfg["alpha0_feature"]
    try:
        alpha0_feature_value(alpha0, af["range"])
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None
    out = {**cfg, "alpha0_feature": {"range": list(af["range"]), "alpha0": float(alpha0)}}
    est = cfg["estimator"]
    if est is not None:
        if est.get("schedule") != "alpha0":
            raise ValueError(f"{where}: an alpha0 feature with an estimator block that is not scheduled "
                             f"({sorted(est)}); expected {{'design': ..., 'schedule': 'alpha0'}}")
        out["estimator"] = kalman_estimator_config(make_core(model, alpha0, observe=observe), est["design"])
    return out


def is_scheduled(meta: dict) -> bool:
    """Whether the policy JSON ``meta`` describes a policy scheduled over α0 (an ``alpha0_feature``)."""
    return bool(meta) and (meta.get("policy") or {}).get("alpha0_feature") is not None


def load_policy(path, meta_path=None, observation_names=None, name=None, alpha0=None) -> RLPolicy:
    """Load an SB3 zip as an :class:`RLPolicy`.

    Parameters
    ----------
    path : str or Path
        The ``.zip`` written by :func:`agents.rl.training.train` (or any SAC/PPO zip).
    meta_path : str or Path, optional
        Its JSON (default: the zip's path with ``.json``). Without a JSON the model must
        take the env's raw observations: ``observation_names`` (default: the measured
        observation of HighAlphaLatDir-v0) with no scaling and no history.
    observation_names : sequence of str, optional
        For a zip without JSON.
    name : str, optional
        Display name (default: the file stem).
    alpha0 : float, optional
        The α0 (deg) of the core the policy will fly. A policy scheduled over α0 (trained with
        ``alpha_range``) needs it: its α0 feature and its estimator (the nominal model's at
        that α0, :func:`config_at_alpha0`) are built there. A policy trained at one α0
        ignores it (it flies with what it was trained with, off-design if α0 differs).

    Raises
    ------
    FileNotFoundError
        No zip at ``path``.
    ValueError
        The zip is not a SAC or PPO model, its observation size does not fit, or its JSON
        lacks a setting (the ``policy`` block, or a hyperparameter of its algorithm); a
        policy scheduled over α0 without ``alpha0`` or with one outside its range.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no SB3 model at {path}")
    meta_path = Path(meta_path) if meta_path is not None else path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    if meta:
        for key in ("algo", "policy", "hyperparameters"):
            if key not in meta:
                raise ValueError(f"{meta_path}: no {key!r} entry; a policy's JSON records algo, policy "
                                 "and hyperparameters (docs/design.md, 'Policy JSON')")
        if meta["algo"] not in ALGOS:
            raise ValueError(f"{meta_path}: algo {meta['algo']!r}; allowed: {', '.join(ALGOS)}")
        check_recorded_hyperparams(meta["algo"], {**ADDED_HYPERPARAMS, **meta["hyperparameters"]}, str(meta_path))
    algos = [meta["algo"]] if meta else list(ALGOS)
    model, errors = None, []
    for algo in algos:
        try:
            model = sb3_class(algo).load(path, device="cpu")
            break
        except Exception as e:  # noqa: BLE001 - report every attempt
            errors.append(f"{algo}: {type(e).__name__}: {e}")
    if model is None:
        raise ValueError(f"{path} is not a loadable SAC or PPO model ({'; '.join(errors)})")
    if meta:
        cfg = meta["policy"]
        if is_scheduled(meta):
            if alpha0 is None:
                lo, hi = cfg["alpha0_feature"]["range"]
                raise ValueError(f"{meta_path}: this policy is scheduled over alpha0 in [{lo:g}, {hi:g}] deg; "
                                 "pass alpha0 (the flown core's, deg) to load_policy")
            cfg = config_at_alpha0(cfg, alpha0, meta["model"], meta.get("observe", "measured"), str(meta_path))
        proc = ObsProcessor.from_config(cfg, f"{meta_path} 'policy'")
    else:
        names = tuple(observation_names or MEASURED)
        proc = ObsProcessor(names, np.ones(len(names)), 1.0)
        if model.observation_space.shape != (len(names),):
            raise ValueError(f"{path} has no JSON beside it and expects observations of shape "
                             f"{model.observation_space.shape}, but the env observes ({len(names)},) {names}; "
                             f"write {meta_path.name} with a 'policy' block (docs/design.md, 'Policy JSON')")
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


def plant_record(core) -> dict:
    """The linear plant a policy was trained on (aircraft name, α0, A and B at trim), recorded
    in its JSON so that a policy flown on changed aircraft tables can be recognised as stale
    (:func:`trained_on`)."""
    return {"aircraft": core.dyn.aircraft.name, "alpha0": float(core.alpha_deg), "model": core.dyn.aero.name,
            "A": np.asarray(core.dyn.A).tolist(), "B": np.asarray(core.dyn.B).tolist()}


def trained_on(meta: dict, core) -> bool:
    """Whether the policy JSON ``meta`` records the plant of ``core`` (False if it records none).

    A policy scheduled over α0 records its plant at one α0 of its range: it was trained on
    ``core`` if α0 is inside the range and the recorded plant is today's at the recorded α0
    (same aircraft, model, A and B: the tables have not changed since)."""
    p = meta.get("plant")
    if not p or p.get("aircraft") != core.dyn.aircraft.name or p.get("model") != core.dyn.aero.name:
        return False
    if is_scheduled(meta):
        lo, hi = meta["policy"]["alpha0_feature"]["range"]
        if not lo - 1e-9 <= core.alpha_deg <= hi + 1e-9:
            return False
        if abs(core.alpha_deg - p["alpha0"]) > 1e-9:
            from highalpha_env.rollout import make_core
            core = make_core(p["model"], p["alpha0"], inputs=core.inputs)
    A, B = np.asarray(p["A"]), np.asarray(p["B"])
    return (A.shape == core.dyn.A.shape and B.shape == core.dyn.B.shape
            and np.allclose(A, core.dyn.A, rtol=1e-9, atol=1e-12) and np.allclose(B, core.dyn.B, rtol=1e-9, atol=1e-12))
