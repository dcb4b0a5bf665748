"""Every controller by name: the one lookup that ``eval.py``, ``highalpha regions`` and
``train.py`` (the imitation teacher) use.

Names (``docs/design.md``, "Controllers"):

=============== ===========================================================================
``none``         the open loop (zero command)
``lqr``          the paper's minimum-energy LQR (Q = 0, R = I) + Kalman estimator
``lqr-bryson``   LQR with Bryson's weights on the departure limits + the same estimator
``place``        the paper's pole placement + the same estimator
``sac``, ``ppo`` the shipped policy for the core's model and α0 (``agents/pretrained/``)
``mpc``          :class:`agents.mpc.MPCPolicy`, registered only when that module exists
``nmpc``         :class:`agents.nmpc.NMPCPolicy` (nonlinear model only; CasADi + IPOPT)
``nmpc-ceiling`` the same from the nonlinear ceiling's plan (:func:`agents.nmpc.ceiling_nmpc`; minutes per row's first decision)
``PATH.safetensors`` a policy file (its JSON beside it, :func:`agents.rl.load_policy`)
``PATH.zip``     an SB3 SAC/PPO zip, only with ``trust_pickle`` (loading it runs its pickles)
=============== ===========================================================================

Every controller is built on a :class:`highalpha_env.env.BatchedLatDir` (or an env wrapping
one) and is a :class:`highalpha_env.policy.Policy` (SB3's ``predict`` with explicit memory).
The library and the ``highalpha`` command reach these names through :data:`CONTROLLERS`, the
entry point ``highalpha.controllers`` of pyproject.toml (:mod:`highalpha_env.policy`).
"""

from __future__ import annotations

import importlib
import importlib.util
from pathlib import Path

from highalpha_env.policy import Policy

from .linear import CLASSICAL_DESIGNS, env_core, make_classical

#: Classical designs: built from the core's linear model; a design can be impossible on a
#: model (e.g. pole placement when (A, B) is not controllable) and then raises ValueError.
CLASSICAL = tuple(CLASSICAL_DESIGNS)
#: Shipped learned policies, looked up by the core's model and α0.
SHIPPED = ("sac", "ppo")
#: Controllers in modules that may be absent: name -> (module, class, options). The class is
#: called with the core, like the classical ones, and keyword options whose values name
#: attributes of the module (read when the controller is made: listing names imports nothing).
#: ``mpc-envelope``: the MPC with the soft task-envelope limits ``agents.mpc.SOFT_LIMITS``
#: (|φ| ≤ 55°, |r| ≤ 55°/s).
OPTIONAL = {"mpc": ("agents.mpc", "MPCPolicy", {}),
            "mpc-envelope": ("agents.mpc", "MPCPolicy", {"soft_limits": "SOFT_LIMITS"}),
            "nmpc": ("agents.nmpc", "NMPCPolicy", {}),
            "nmpc-ceiling": ("agents.nmpc", "ceiling_nmpc", {})}

#: Controllers that solve an optimisation per row and decision (``mpc``: one QP each), ~10³ times
#: slower per flown point than the others: ``eval.py`` flies them on a coarser lattice
#: (``--slow-grid``) and records that lattice per controller.
SLOW = frozenset({"mpc", "mpc-envelope", "nmpc", "nmpc-ceiling"})


def is_slow(name: str) -> bool:
    """Whether controller ``name`` is in :data:`SLOW` (eval.py's coarse-lattice controllers)."""
    return name in SLOW


def _optional_available(name: str) -> bool:
    module = OPTIONAL[name][0]
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def controller_names() -> tuple:
    """The names :func:`make_controller` accepts (besides ``PATH.zip``), in table order."""
    return CLASSICAL + SHIPPED + tuple(n for n in OPTIONAL if _optional_available(n))


#: Suffixes of a learned policy given by path: a policy file, or an SB3 zip (trusted only).
POLICY_FILE_SUFFIXES = (".safetensors", ".zip")


def is_zip(name: str) -> bool:
    """Whether ``name`` denotes a learned policy by path (``.safetensors``, or an SB3 ``.zip``)."""
    return str(name).endswith(POLICY_FILE_SUFFIXES)


def controller_label(name: str) -> str:
    """The name a controller appears under in tables, JSON and recordings (a policy file: its stem)."""
    return Path(name).stem if is_zip(name) else name


def check_controller_name(name: str) -> str:
    """``name`` if it is a registered name or an existing policy file; else ValueError saying what is allowed."""
    if name in controller_names():
        return name
    if is_zip(name):
        if not Path(name).is_file():
            raise ValueError(f"controller {name!r}: no such file")
        return name
    raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(controller_names())} "
                     "or a path to a policy .safetensors (an SB3 .zip with --trust-pickle)")


def core_model_name(core) -> str:
    """The aerodynamic model name of a core (``"unsteady"``, ``"derivative"``, ``"nonlinear"``, ...)."""
    return env_core(core).dyn.aero.name


def make_controller(name: str, core, design_core=None, trust_pickle: bool = False) -> Policy:
    """The controller ``name`` (module docstring) designed on or loaded for ``core``.

    Parameters
    ----------
    name : str
        A name of :func:`controller_names` or a path to an SB3 ``.zip``.
    core : BatchedLatDir or gymnasium.Env
        The plant the controller will fly: the classical designs use its linear model and
        inputs, ``sac``/``ppo`` pick the shipped policy of its model and α0.
    design_core : BatchedLatDir or gymnasium.Env, optional
        Design on this model instead, fly on ``core`` (design vs plant): the classical designs
        take its linear model (the estimator runs it on the plant's measurements),
        ``sac``/``ppo`` the shipped policy trained on its model; ``mpc`` and zips refuse it.
    trust_pickle : bool
        Allow an SB3 ``.zip`` by path (its pickles run on load, :func:`agents.rl.load_policy`).

    Raises
    ------
    ValueError
        Unknown name, or a classical design impossible on this model.
    FileNotFoundError
        No shipped policy for the core's model and α0, or no file at the path.
    """
    check_controller_name(name)
    if name in CLASSICAL:
        return make_classical(name, core, design=design_core)
    if design_core is not None and name not in SHIPPED:
        raise ValueError(f"controller {name!r} cannot be designed on another model than the plant; "
                         f"design_core applies to {', '.join(CLASSICAL + SHIPPED)}")
    if name in SHIPPED or is_zip(name):
        from .rl.policy import load_policy, pretrained_path  # torch and SB3: only when asked for
        c = env_core(core if design_core is None else design_core)
        if is_zip(name):  # alpha0: where a policy scheduled over alpha0 builds its estimator
            return load_policy(name, alpha0=c.alpha_deg, trust_pickle=trust_pickle)
        return load_policy(pretrained_path(name, core_model_name(c), c.alpha_deg), name=name, alpha0=c.alpha_deg)
    module, cls, options = OPTIONAL[name]
    mod = importlib.import_module(module)
    return getattr(mod, cls)(core, **{k: getattr(mod, v) for k, v in options.items()})


class _Controllers:
    """This package's controllers as a :class:`highalpha_env.policy.ControllerProvider`: what the
    entry point ``highalpha.controllers`` / ``agents`` (pyproject.toml) hands to the library."""

    names = staticmethod(controller_names)
    check = staticmethod(check_controller_name)
    make = staticmethod(make_controller)

    @staticmethod
    def accepts(name: str) -> bool:
        return name in controller_names() or is_zip(name)


#: The provider the entry point names.
CONTROLLERS = _Controllers()
