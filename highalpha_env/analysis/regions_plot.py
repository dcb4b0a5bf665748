"""Figures of controllability and attraction regions (``highalpha regions --plot/--fig10``, ``eval.py``).

Built on :class:`matplotlib.figure.Figure` directly (no pyplot), so drawing sets no global
backend state: the caller's matplotlib configuration is untouched.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from .controllability import RateLimitedRegion
from .regions import (Slice, attraction_mask, auto_bounds, controllable_mask, convergence_horizon, coverage,
                      recoverable_mask,
                      input_limits, slice_boundary)

AXIS_LABEL = {"beta": "β [deg]", "p": "p [deg/s]", "r": "r [deg/s]", "phi": "φ [deg]"}


def draw_boundary(ax, dyn, sl: Slice, inputs: str, rate_limits: bool, label: str, **kw):
    """The controllable region's boundary polygon in the slice (exact radial function, 180 rays)."""
    B, u_max, rate = input_limits(dyn, inputs, rate_limits)
    poly = slice_boundary(RateLimitedRegion(dyn.A, B, u_max, rate), dyn, sl)
    if poly is not None:
        poly = np.vstack([poly, poly[:1]])
        ax.plot(poly[:, 0], poly[:, 1], label=label, **kw)
    (x0, x1), (y0, y1) = sl.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def draw_recoverable(ax, dyn, sl: Slice, constraints, inputs: str, rate_limits: bool, label: str, **kw):
    """The recoverable set's polygon in C (:func:`~.regions.recoverable_mask`) with ``inputs``;
    returns its lattice mask. ``label`` gets the share of the window it covers."""
    mask, poly = recoverable_mask(dyn, sl, constraints, inputs, rate_limits)[:2]
    closed = np.vstack([poly, poly[:1]])
    ax.plot(closed[:, 0], closed[:, 1], label=f"{label} ({mask.mean():.0%} of the window)", **kw)
    return mask


def _constrained(core, constraints) -> bool:
    """A set C to draw recoverable sets in: given, not ``none``, on a linear model (the LP's)."""
    return (constraints is not None and constraints.name != "none"
            and not getattr(core.dyn.aero, "is_nonlinear", False))


def draw_mask(ax, sl: Slice, mask, **kw):
    """The outline of a lattice mask (contour at 0.5)."""
    a, b = sl.axes_deg()
    ax.contour(a, b, mask.reshape(sl.grid, sl.grid).astype(float), levels=[0.5], **kw)


def fill_mask(ax, sl: Slice, mask, color, label, alpha=0.35):
    """A lattice mask as a filled area with a legend entry."""
    a, b = sl.axes_deg()
    ax.contourf(a, b, mask.reshape(sl.grid, sl.grid).astype(float), levels=[0.5, 1.5], colors=[color],
                alpha=alpha)
    if label:
        ax.plot([], [], "s", color=color, alpha=0.5, label=label)


def label_axes(ax, sl: Slice):
    """Axis labels of the slice's two states, with a light grid."""
    ax.set_xlabel(AXIS_LABEL[sl.names[0]])
    ax.set_ylabel(AXIS_LABEL[sl.names[1]])
    ax.grid(alpha=0.3)


def plot_slice(path, out: dict, sl: Slice, ctrl, att):
    """One slice: the controllability boundary and the controller's attraction region (PNG)."""
    fig = Figure(figsize=(5.5, 4.5))
    ax = fig.subplots()
    fill_mask(ax, sl, att, "tab:blue", f"attraction, {out['controller']} ({out['coverage']:.0%} of the controllable)")
    draw_mask(ax, sl, ctrl, colors="k", linewidths=2)
    ax.plot([], [], "k-", label=f"controllable ({out['controllable_fraction']:.0%})")
    poly = (out.get("nonlinear_ceiling") or {}).get("slice_polygon_deg")
    if poly:  # the nonlinear plant's optimal-control ceiling: its rays' polygon (coarse, inscribed)
        closed = np.vstack([poly, poly[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="tab:green", lw=2, ls="--",
                label=f"recoverable in C = {out['nonlinear_ceiling']['constraints']}, T = "
                      f"{out['nonlinear_ceiling']['T_s']:g} s ({len(poly) // 2} rays, mirrored)")
    label_axes(ax, sl)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"{out['model']}, α0 = {out['alpha']:g}°, inputs {'+'.join(out['inputs'])}\n"
                 + convention_text(out["criterion"], out["lag_start"], out["estimator_start"],
                                   f", {out['horizon_s']:.0f} s"), fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def convention_text(criterion: str, lag_start: str, estimator_start: str, horizon: str = "") -> str:
    """The conventions a region figure holds fixed, as printed on it."""
    crit = {"convergence": f"convergence{horizon} (saturated closed loop, no envelope)",
            "task": "task (recovery box within 30 s, departure envelope)"}[criterion]
    lag = {"zero": "zero (sudden sideslip)", "quasi-steady": "quasi-steady C_d = C_β,d β (developed sideslip)"}[lag_start]
    return f"criterion: {crit}\nlag start: {lag};  estimator start: {estimator_start}"


def _slice(core, names, grid, lag_start, inputs="tv,aileron", rate_limits=True):
    return Slice.make(names, auto_bounds(core.dyn, names, inputs, rate_limits, lag_start), grid,
                      core.state_names, lag_start)


def _attraction_panel(ax, core, sl, policies, criterion, estimator_start, cache, rate_limits=True, constraints=None):
    """Attraction regions of ``policies`` over the controllable region in one slice; with
    ``constraints`` (a ConstraintSet the core's limits were tightened to) also the recoverable
    set under it, against which the coverage is then given."""
    ctrl = controllable_mask(core.dyn, sl, "tv,aileron", rate_limits)
    rec = None
    if constraints is not None and not getattr(core.dyn.aero, "is_nonlinear", False):
        if ("recoverable", sl) not in cache:
            cache[("recoverable", sl)] = recoverable_mask(core.dyn, sl, constraints, "tv,aileron", rate_limits)[:2]
        rec, poly = cache[("recoverable", sl)]
    for name, (pol, color) in policies.items():
        key = (name, sl)
        if key not in cache:
            cache[key] = attraction_mask(pol, core, sl, criterion, estimator_start=estimator_start)
        att = cache[key]
        if rec is None:
            fill_mask(ax, sl, att, color, f"attraction, {name} ({coverage(att, ctrl):.0%} of the controllable)")
        else:
            fill_mask(ax, sl, att, color, f"attraction, {name} ({coverage(att, rec):.0%} of the recoverable)")
    draw_mask(ax, sl, ctrl, colors="k", linewidths=2)
    ax.plot([], [], "k-", label=f"controllable ({ctrl.mean():.0%} of the window)")
    if rec is not None:
        closed = np.vstack([poly, poly[:1]])
        ax.plot(closed[:, 0], closed[:, 1], color="tab:green", lw=2, ls="--",
                label=f"recoverable in C = {constraints.name} ({rec.mean():.0%} of the window)")


def _names(sl):
    return ", ".join("β" if n == "beta" else n for n in sl.names)


def _horizons(core, policies, criterion):
    if criterion != "convergence":
        return ""
    hs = ", ".join(f"{n} {convergence_horizon(p, core):.0f} s" for n, (p, _) in policies.items()
                   if getattr(p, "K", None) is not None)
    return f", horizon 10 τ_slow ({hs})" if hs else ""


def plot_fig10(path, core, policies: dict, grid: int = 41, model: str | None = None,
               criterion: str = "convergence", lag_start: str = "quasi-steady", estimator_start: str = "measured",
               constraints=None):
    """The paper's Fig. 10 (unsteady model, α0 = 40° by default of the CLI).

    (a) thrust vectoring + aileron vs aileron alone, controllable regions in (β, p); (b) the
    same inputs with and without the 50°/s rate limit in (β, r) — in a set C (below) each
    beside its recoverable set in C, what the state constraints leave of it; (c), (d) the attraction
    regions of ``policies`` ({name: (policy, color)}: the paper's LQR and pole placement) over
    the controllable region in (β, p) and (β, r). ``core`` is noise-free, both inputs, with
    the envelope that ``criterion`` needs. Windows: 1.3 × the region's extent per axis.
    ``constraints``: the ConstraintSet the core's limits were tightened to
    (``BatchedLatDir.limit_states``), drawn with its recoverable set and named in the title;
    None (or the ``none`` set): the paper's unbounded linearised convention.
    """
    model = model or core.dyn.aero.name
    fig = Figure(figsize=(11, 9))
    axes = fig.subplots(2, 2)
    sp = _slice(core, "beta,p", grid, lag_start)
    both = controllable_mask(core.dyn, sp, "tv,aileron", True)
    ail = controllable_mask(core.dyn, sp, "aileron", True)
    ax = axes[0, 0]
    cell = sp.cell_area()
    draw_boundary(ax, core.dyn, sp, "tv,aileron", True, f"δ_Tψ + δ_a ({both.sum() * cell:.3g} deg²/s)",
                  color="k", lw=2)
    draw_boundary(ax, core.dyn, sp, "aileron", True, f"δ_a only ({ail.sum() * cell:.3g} deg²/s, "
                  f"{ail.sum() / max(both.sum(), 1):.0%})", color="tab:red", lw=2, ls="--")
    if _constrained(core, constraints):  # what C leaves of each: the recoverable sets, dotted
        draw_recoverable(ax, core.dyn, sp, constraints, "tv,aileron", True, "recoverable in C, δ_Tψ + δ_a",
                         color="k", lw=1.5, ls=":")
        draw_recoverable(ax, core.dyn, sp, constraints, "aileron", True, "recoverable in C, δ_a only",
                         color="tab:red", lw=1.5, ls=":")
    ax.set_title("(a) effect of thrust vectoring, (β, p)")
    wide = _slice(core, "beta,r", grid, lag_start, rate_limits=False)  # holds the larger, unrated region
    amp = controllable_mask(core.dyn, wide, "tv,aileron", False)
    rated = controllable_mask(core.dyn, wide, "tv,aileron", True)
    ax = axes[0, 1]
    draw_boundary(ax, core.dyn, wide, "tv,aileron", False, "amplitude limits only", color="tab:gray", lw=2, ls="--")
    draw_boundary(ax, core.dyn, wide, "tv,aileron", True,
                  f"with 50°/s rate limits ({rated.sum() / max(amp.sum(), 1):.0%} of the area)", color="k", lw=2)
    if _constrained(core, constraints):
        draw_recoverable(ax, core.dyn, wide, constraints, "tv,aileron", False, "recoverable in C, amplitude only",
                         color="tab:gray", lw=4, alpha=0.5)  # wide: the rated set may lie on it
        draw_recoverable(ax, core.dyn, wide, constraints, "tv,aileron", True, "recoverable in C, rate-limited",
                         color="k", lw=1.5, ls=":")
    ax.set_title("(b) effect of the rate limit, (β, r)")
    sr = _slice(core, "beta,r", grid, lag_start)
    cache = {}
    for ax, sl, tag in ((axes[1, 0], sp, "(c)"), (axes[1, 1], sr, "(d)")):
        _attraction_panel(ax, core, sl, policies, criterion, estimator_start, cache, constraints=constraints)
        ax.set_title(f"{tag} {' vs '.join(policies)}, ({_names(sl)})")
    for ax, sl in zip(axes.flat, (sp, wide, sp, sr)):
        label_axes(ax, sl)
        ax.legend(fontsize=7, loc="upper right")
    _finish(fig, path, f"Fig. 10: controllability and attraction regions, {model} model, α0 = {core.alpha_deg:g}°",
            core, policies, criterion, lag_start, estimator_start, constraints)
    return cache


def plot_fig11(path, core, policies: dict, grid: int = 41, model: str | None = None,
               criterion: str = "convergence", lag_start: str = "quasi-steady", estimator_start: str = "measured",
               cache: dict | None = None, constraints=None):
    """The paper's Fig. 11: attraction regions of pole placement (a: (β, p), b: (p, r)) and of
    the LQR (c: (β, p), d: (p, r)) over the controllable region. ``policies`` must hold
    ``"place"`` and ``"lqr"`` ({name: (policy, color)}); ``cache`` reuses masks of
    :func:`plot_fig10`."""
    model = model or core.dyn.aero.name
    cache = {} if cache is None else cache
    fig = Figure(figsize=(11, 9))
    axes = fig.subplots(2, 2)
    sp = _slice(core, "beta,p", grid, lag_start)
    spr = _slice(core, "p,r", grid, lag_start)
    tags = iter("abcd")
    for row, name in enumerate(("place", "lqr")):
        for col, sl in enumerate((sp, spr)):
            ax = axes[row, col]
            _attraction_panel(ax, core, sl, {name: policies[name]}, criterion, estimator_start, cache,
                              constraints=constraints)
            ax.set_title(f"({next(tags)}) {name}, ({_names(sl)})")
            label_axes(ax, sl)
            ax.legend(fontsize=7, loc="upper right")
    _finish(fig, path, f"Fig. 11: attraction regions, {model} model, α0 = {core.alpha_deg:g}°",
            core, policies, criterion, lag_start, estimator_start, constraints)
    return cache


def _finish(fig, path, title, core, policies, criterion, lag_start, estimator_start, constraints=None):
    """The figure's title over the convention it was drawn in (criterion, lag and estimator start,
    horizons, constraint set), laid out and saved."""
    if constraints is None or constraints.name == "none":
        ctext = "constraints: none (the paper's unbounded linearised convention)"
    else:
        lim = ", ".join(f"|{k.split('_')[0]}| ≤ {v:.0f}" for k, v in constraints.to_json()["limits"].items() if v is not None)
        ctext = f"constraints: {constraints.name} ({lim}); a flight leaving them is not attracted"
    fig.suptitle(title + "\n" + convention_text(criterion, lag_start, estimator_start,
                                                _horizons(core, policies, criterion)) + "\n" + ctext, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.92))
    fig.savefig(path, dpi=120)
