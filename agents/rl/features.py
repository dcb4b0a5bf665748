"""What an RL policy sees: fixed observation scaling and a per-row history, batched.

The *same* code runs inside the training wrapper (N = 1) and inside the policy. The history
is an array the caller holds (:meth:`ObsProcessor.start`, :meth:`ObsProcessor.advance`), so
a policy can hand it back as SB3's explicit ``state``; the training wrapper keeps one in
the processor itself (:meth:`ObsProcessor.reset`, :meth:`ObsProcessor.push`).
"""

from __future__ import annotations

import math

import numpy as np

from highalpha_env.env import DEPARTURE

#: Scale of a lag state (a moment coefficient): its static value near the departure limit is 0.16–0.24.
LAG_SCALE = 0.25
_RIGID_SCALE = {"beta": math.radians(DEPARTURE["beta_deg"]), "p": math.radians(DEPARTURE["p_dps"]),
                "r": math.radians(DEPARTURE["r_dps"]), "phi": math.radians(DEPARTURE["phi_deg"])}
#: Config keys of :meth:`ObsProcessor.config`; all are required by :meth:`ObsProcessor.from_config`.
CONFIG_KEYS = ("observation_names", "n_stack", "stride", "features", "dt", "action_repeat", "obs_scale", "estimator",
               "feature_norm")
#: Config keys added after policies were shipped, with the value that describes a policy whose
#: JSON was written before the key existed (the feature did not exist then): no α0 feature.
ADDED_CONFIG_KEYS = {"alpha0_feature": None}
#: Keys of the ``estimator`` block (a steady-state Kalman estimator, :class:`agents.linear.KalmanEstimator`).
ESTIMATOR_KEYS = ("design", "state_names", "A", "B", "L", "period_s")


def kalman_estimator_config(core, design: str = "lqr-bryson") -> dict:
    """The ``estimator`` block of the Kalman estimator the classical design ``design`` uses on ``core``.

    The policy then sees what the LQR sees: x̂ = (β̂, p̂, r̂, φ̂, Ĉ_l,d, Ĉ_n,d) of the estimator
    x̂̇ = A x̂ + B δ + L (y − C x̂) (paper §IV.B.2, :class:`agents.linear.KalmanEstimator`),
    run every control period on the measured (β, p, r, φ) and the applied deflections, with
    the gain L of ``design`` (Qn = I, Rn = I). The matrices are recorded, so a shipped policy
    needs nothing but its JSON.

    Parameters
    ----------
    core : BatchedLatDir
        The env whose linear model (A, B at its α0) the estimator is designed on.
    design : str
        A classical controller of :data:`agents.linear.CLASSICAL_DESIGNS` with an estimator.
    """
    from agents.linear import make_classical
    pol = make_classical(design, core)
    if getattr(pol, "estimator", None) is None:
        raise ValueError(f"{design!r} on this env has no Kalman estimator (a fully measured state: "
                         "use features 'stack' or 'diff' without an estimator)")
    return {"design": design, "state_names": list(core.state_names), "A": pol.dyn.A.tolist(),
            "B": pol.dyn.B.tolist(), "L": pol.estimator.L.tolist(), "period_s": float(core.dt)}


def check_alpha_range(alpha_range) -> tuple:
    """``(lo, hi)`` (deg) of an α0 range ``[lo, hi]`` with lo < hi, both finite; else ValueError."""
    try:
        lo, hi = (float(v) for v in alpha_range)
    except (TypeError, ValueError):
        raise ValueError(f"alpha_range = {alpha_range!r} must be [lo, hi] in deg") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise ValueError(f"alpha_range = {alpha_range!r} must be [lo, hi] with lo < hi (deg)")
    return lo, hi


def alpha0_feature_value(alpha0: float, alpha_range) -> float:
    """The α0 feature (2 α0 − lo − hi)/(hi − lo): −1 at lo, +1 at hi (α0 and the range in deg).

    Raises
    ------
    ValueError
        α0 outside the range: a policy scheduled over α0 has never seen it (no extrapolation).
    """
    lo, hi = check_alpha_range(alpha_range)
    a = float(alpha0)
    if not lo - 1e-9 <= a <= hi + 1e-9:
        raise ValueError(f"alpha0 = {a:g} deg is outside the range [{lo:g}, {hi:g}] deg this policy was trained "
                         "over; fly it inside that range (or train one over a range that holds it)")
    return (2.0 * a - lo - hi) / (hi - lo)


def scheduled_form(cfg: dict) -> dict:
    """A processor config as a policy scheduled over α0 saves it: without what depends on the α0 flown.

    The α0 of ``alpha0_feature`` becomes None and the estimator block keeps only its
    ``design`` (with ``"schedule": "alpha0"``): :func:`agents.rl.policy.load_policy` rebuilds
    both at the α0 of the core the policy flies. A config without an α0 feature is returned
    as it is.
    """
    if cfg.get("alpha0_feature") is None:
        return cfg
    out = dict(cfg)
    out["alpha0_feature"] = {"range": list(cfg["alpha0_feature"]["range"]), "alpha0": None}
    if cfg["estimator"] is not None:
        out["estimator"] = {"design": cfg["estimator"]["design"], "schedule": "alpha0"}
    return out


def obs_scale(observation_names, deflection_max_rad: float) -> np.ndarray:
    """Fixed scales of the observation entries (rad, rad/s; 1 at a state's departure limit).

    Parameters
    ----------
    observation_names : sequence of str
    deflection_max_rad : float
        The deflection limit (the core's ``command_scale_rad``), the scale of δ_t, δ_a.

    Returns
    -------
    (len(names),) array: the departure limits for β, p, r, φ, ``deflection_max_rad`` for the
    deflections, :data:`LAG_SCALE` for lag states.
    """
    return np.array([_RIGID_SCALE[n] if n in _RIGID_SCALE else deflection_max_rad if n.startswith("delta_")
                     else LAG_SCALE for n in observation_names])


class ObsProcessor:
    """Scaled observations with a per-row history of ``n_stack`` samples, ``stride`` apart.

    Parameters
    ----------
    observation_names : sequence of str
        The env's observation entries (``env.unwrapped.observation_names``).
    scale : (obs_dim,) array
        Observation scales (:func:`obs_scale`); recorded in the policy's JSON.
    dt : float
        Period between two samples of the history, s: the decision period (for ``"diff"``).
    n_stack : int
        Number of samples in the feature vector (≥ 1), newest first.
    stride : int
        Samples between the stacked ones (≥ 1).
    features : {"stack", "diff"}
        ``"stack"``: ``(z_t, z_{t−s}, z_{t−2s}, …)`` with z the scaled observation and s the
        stride. ``"diff"``: ``(z_t, (z_t − z_{t−s})/(s dt), (z_{t−s} − z_{t−2s})/(s dt), …)``,
        the same information with the rates of change (1/s) spelled out, so that the network
        need not find differences of nearly equal inputs (the roll acceleration, which carries
        the unmeasured vortex-lag moment, is a difference of 10⁻³ of the scaled p).
    action_repeat : int
        Control periods per decision of the policy that uses this processor (bookkeeping for
        :class:`~agents.rl.policy.RLPolicy`: the history holds one sample per decision).
    estimator : dict or None
        None: a sample is the env's observation. A dict (:func:`kalman_estimator_config`):
        a Kalman estimator runs every control period on the observation (β, p, r, φ and the
        applied δ_t, δ_a) and a sample is (x̂, δ_t, δ_a), the estimated full state and the
        deflections; ``scale`` is then that of those entries (:attr:`sample_names`). Its
        memory is a separate array pair (:meth:`estimator_start`, :meth:`estimator_advance`).
    feature_norm : dict or None
        ``{"mean": (feature_dim,), "std": (feature_dim,), "clip": c}``: features are then
        ``clip((f − mean) / std, −c, c)``, the frozen statistics of SB3's ``VecNormalize`` the
        policy was trained behind (:meth:`with_feature_norm`); None: the features as they are.
    alpha0_feature : dict or None
        ``{"range": [lo, hi], "alpha0": a}`` (deg): the trim angle of attack the rows fly at,
        appended as the last feature (before ``feature_norm``), normalised to
        (2a − lo − hi)/(hi − lo) ∈ [−1, 1] over the range a policy scheduled over α0 was
        trained on (:func:`alpha0_feature_value`). None: no such feature (a policy of one α0).

    Notes
    -----
    Features have shape ``(N, n_stack · obs_dim)``, newest first. At an episode start the
    history is filled with that first observation (as if the aircraft had been there for a
    while; rates 0). A history is an array (N, length, obs_dim), oldest first.
    """

    def __init__(self, observation_names, scale, dt: float, n_stack: int = 1, stride: int = 1,
                 features: str = "stack", action_repeat: int = 1, estimator: dict | None = None,
                 feature_norm: dict | None = None, alpha0_feature: dict | None = None):
        if features not in ("stack", "diff"):
            raise ValueError(f"features = {features!r}; allowed: 'stack', 'diff'")
        for key, v in (("action_repeat", action_repeat), ("n_stack", n_stack), ("stride", stride)):
            if not (isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{key} = {v!r} must be an integer >= 1")
        if not (isinstance(dt, (int, float)) and dt > 0):
            raise ValueError(f"dt = {dt!r} must be a period > 0 s")
        self.observation_names = tuple(observation_names)
        self.estimator_config, self._kf = self._make_estimator(estimator)
        #: entries of one history sample: the observation, or (x̂, δ_t, δ_a) with an estimator
        self.sample_names = (self.observation_names if self._kf is None
                             else tuple(estimator["state_names"]) + ("delta_t", "delta_a"))
        self.obs_dim = len(self.sample_names)
        self.scale = np.asarray(scale, dtype=float)
        if self.scale.shape != (self.obs_dim,) or not np.all(self.scale > 0):
            raise ValueError(f"scale must hold {self.obs_dim} positive numbers for {self.sample_names}, "
                             f"got {np.asarray(scale).tolist()}")
        self.mode, self.dt, self.action_repeat = features, float(dt), int(action_repeat)
        self.n_stack, self.stride = int(n_stack), int(stride)
        self.length = (self.n_stack - 1) * self.stride + 1  # samples kept
        self._pick = np.arange(self.length - 1, -1, -self.stride)  # newest first
        self.hist = None  # the history of reset/push (training wrapper)
        self.alpha0_feature, self._alpha_z = None, None
        if alpha0_feature is not None:
            if not isinstance(alpha0_feature, dict) or set(alpha0_feature) != {"range", "alpha0"}:
                raise ValueError(f"alpha0_feature must be None or a dict with range, alpha0 (deg); got {alpha0_feature!r}")
            lo, hi = check_alpha_range(alpha0_feature["range"])
            self._alpha_z = alpha0_feature_value(alpha0_feature["alpha0"], (lo, hi))
            self.alpha0_feature = {"range": [lo, hi], "alpha0": float(alpha0_feature["alpha0"])}
        self.feature_norm = None
        if feature_norm is not None:
            if not isinstance(feature_norm, dict) or set(feature_norm) != {"mean", "std", "clip"}:
                raise ValueError(f"feature_norm must be None or a dict with mean, std, clip; got {feature_norm!r}")
            m, sd = (np.asarray(feature_norm[k], float) for k in ("mean", "std"))
            if m.shape != (self.feature_dim,) or sd.shape != m.shape or not np.all(sd > 0):
                raise ValueError(f"feature_norm mean and std must be ({self.feature_dim},) with std > 0, "
                                 f"got {m.shape}, {sd.shape}")
            self.feature_norm = {"mean": m.tolist(), "std": sd.tolist(), "clip": float(feature_norm["clip"])}
            self._fn = (m, sd, float(feature_norm["clip"]))

    def with_feature_norm(self, mean, var, epsilon: float, clip: float) -> "ObsProcessor":
        """This processor with SB3 ``VecNormalize``'s observation statistics frozen into it
        (std = sqrt(var + epsilon), as VecNormalize divides)."""
        cfg = self.config()
        cfg["feature_norm"] = {"mean": np.asarray(mean, float).tolist(),
                               "std": np.sqrt(np.asarray(var, float) + epsilon).tolist(), "clip": float(clip)}
        return ObsProcessor.from_config(cfg)

    @property
    def feature_dim(self) -> int:
        return self.n_stack * self.obs_dim + (self.alpha0_feature is not None)

    # ------------------------------------------------------------ estimator (optional)
    def _make_estimator(self, cfg):
        if cfg is None:
            return None, None
        if not isinstance(cfg, dict):
            raise ValueError(f"estimator must be None or a dict with {', '.join(ESTIMATOR_KEYS)}, got {cfg!r}")
        missing = [k for k in ESTIMATOR_KEYS if k not in cfg]
        if missing:
            raise ValueError(f"estimator block lacks {', '.join(missing)} (required: {', '.join(ESTIMATOR_KEYS)})")
        need = ("beta", "p", "r", "phi", "delta_t", "delta_a")
        absent = [s for s in need if s not in self.observation_names]
        if absent:
            raise ValueError(f"an estimator needs the observation entries {need}; {absent} are not in "
                             f"{self.observation_names}")
        from agents.linear import KalmanEstimator
        kf = KalmanEstimator(cfg["A"], cfg["B"], cfg["L"], float(cfg["period_s"]))
        if kf.n != len(cfg["state_names"]):
            raise ValueError(f"estimator A is {kf.n}x{kf.n} but names {len(cfg['state_names'])} states")
        self._y_idx = [self.observation_names.index(s) for s in need[:4]]
        self._d_idx = [self.observation_names.index(s) for s in need[4:]]
        return {k: cfg[k] for k in ESTIMATOR_KEYS}, kf

    @property
    def has_estimator(self) -> bool:
        return self._kf is not None

    def estimator_start(self, obs: np.ndarray):
        """Estimator memory ``(x̂ (N, n), (δ, y) (N, 6))`` started from observations (N, obs);
        None without an estimator."""
        if self._kf is None:
            return None
        obs = self._raw(obs)
        y, dy = obs[:, self._y_idx], np.hstack([obs[:, self._d_idx], obs[:, self._y_idx]])
        return self._kf.start(y), dy

    def estimator_advance(self, est, obs: np.ndarray, episode_start=None):
        """The estimator memory one control period on, with this period's observations (N, obs);
        rows with ``episode_start`` restart from them. None without an estimator."""
        if self._kf is None:
            return None
        obs = self._raw(obs)
        xhat, dy_prev = est
        if xhat.shape != (len(obs), self._kf.n):
            raise ValueError(f"estimator memory holds {xhat.shape[0]} rows, the observation {len(obs)}")
        y, dy = obs[:, self._y_idx], np.hstack([obs[:, self._d_idx], obs[:, self._y_idx]])
        xhat = self._kf.advance(xhat, dy_prev, dy)
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=bool).reshape(-1)
            if es.any():
                xhat[es] = self._kf.start(y[es])
        return xhat, dy

    def sample(self, obs: np.ndarray, est=None) -> np.ndarray:
        """One history sample (N, obs_dim) per row: the observation, or (x̂, δ) with an estimator."""
        if self._kf is None:
            return np.asarray(obs, dtype=float)
        return np.hstack([est[0], self._raw(obs)[:, self._d_idx]])

    def _raw(self, obs):
        z = np.asarray(obs, dtype=float)
        if z.ndim != 2 or z.shape[1] != len(self.observation_names):
            raise ValueError(f"observations must have shape (N, {len(self.observation_names)}) "
                             f"{self.observation_names}, got {z.shape}")
        return z

    # ------------------------------------------------------------ stateless (policies)
    def start(self, obs: np.ndarray) -> np.ndarray:
        """A history (N, length, obs_dim) that starts every row from ``obs`` (N, obs_dim)."""
        z = self._scaled(obs)
        return np.repeat(z[:, None, :], self.length, axis=1)

    def advance(self, hist: np.ndarray, obs: np.ndarray, episode_start=None, rows=None) -> np.ndarray:
        """A new history: ``obs`` (N, obs_dim) appended to the rows selected by the bool mask
        ``rows`` (default all); rows with ``episode_start`` restart from ``obs``."""
        z = self._scaled(obs)
        if hist.shape != (len(z), self.length, self.obs_dim):
            raise ValueError(f"history of shape {hist.shape} does not fit {len(z)} observations "
                             f"({self.length} samples of {self.obs_dim})")
        h = hist.copy()
        sel = slice(None) if rows is None else np.asarray(rows, bool)
        if self.length > 1:
            h[sel, :-1] = hist[sel, 1:]
        h[sel, -1] = z[sel]
        if episode_start is not None:
            es = np.asarray(episode_start, dtype=bool).reshape(-1)
            if es.any():
                h[es] = z[es, None, :]
        return h

    def features_of(self, hist: np.ndarray) -> np.ndarray:
        """Features (N, feature_dim) of a history."""
        h = hist[:, self._pick]  # (N, n_stack, obs_dim), newest first
        if self.mode == "diff" and self.n_stack > 1:
            h = np.concatenate((h[:, :1], (h[:, :-1] - h[:, 1:]) / (self.stride * self.dt)), axis=1)
        f = h.reshape(len(h), -1)
        if self._alpha_z is not None:
            f = np.hstack([f, np.full((len(f), 1), self._alpha_z)])
        if self.feature_norm is not None:
            m, sd, c = self._fn
            f = np.clip((f - m) / sd, -c, c)
        return f.astype(np.float32)

    # ------------------------------------------------------------ stateful (training wrapper)
    def reset(self, obs: np.ndarray) -> np.ndarray:
        """Start the processor's own history from ``obs`` (N, obs_dim); returns the features."""
        self.hist = self.start(obs)
        return self.features()

    def push(self, obs: np.ndarray, episode_start=None, rows=None) -> np.ndarray:
        """Append ``obs`` to the processor's own history (see :meth:`advance`); returns the features."""
        if self.hist is None:
            raise RuntimeError("ObsProcessor.push before reset: call reset(obs) at the episode start")
        self.hist = self.advance(self.hist, obs, episode_start, rows)
        return self.features()

    def features(self) -> np.ndarray:
        return self.features_of(self.hist)

    def _scaled(self, obs):
        z = np.asarray(obs, dtype=float)
        if z.ndim != 2 or z.shape[1] != self.obs_dim:
            raise ValueError(f"samples must have shape (N, {self.obs_dim}) {self.sample_names}, "
                             f"got {z.shape}")
        return z / self.scale

    def config(self) -> dict:
        """Everything :meth:`from_config` needs (saved as the ``policy`` block of a policy's JSON;
        ``alpha0_feature`` only when there is one, so a config of one α0 reads as before it existed)."""
        cfg = {"observation_names": list(self.observation_names), "n_stack": self.n_stack,
               "stride": self.stride, "features": self.mode, "dt": self.dt, "action_repeat": self.action_repeat,
               "obs_scale": self.scale.tolist(), "estimator": self.estimator_config,
               "feature_norm": self.feature_norm}
        if self.alpha0_feature is not None:
            cfg["alpha0_feature"] = dict(self.alpha0_feature)
        return cfg

    @classmethod
    def from_config(cls, cfg: dict, where: str = "policy config") -> "ObsProcessor":
        """The processor of a :meth:`config` dict; every key of :data:`CONFIG_KEYS` is required (those
        of :data:`ADDED_CONFIG_KEYS` may be absent from a config written before they existed)."""
        missing = [k for k in CONFIG_KEYS if k not in cfg]
        if missing:
            raise ValueError(f"{where}: missing {', '.join(missing)} (required: {', '.join(CONFIG_KEYS)})")
        cfg = {**ADDED_CONFIG_KEYS, **cfg}
        return cls(cfg["observation_names"], cfg["obs_scale"], cfg["dt"], cfg["n_stack"], cfg["stride"],
                   cfg["features"], cfg["action_repeat"], cfg["estimator"], cfg["feature_norm"],
                   cfg["alpha0_feature"])
