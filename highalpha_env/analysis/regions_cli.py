"""``highalpha regions``: controllability and attraction regions in a slice (paper Fig. 10–11)."""

from __future__ import annotations

import json

import numpy as np

from ..aero import MODELS
from .controllability import RateLimitedRegion
from .regions import (INPUTS, Slice, ZeroPolicy, _limits, attraction_mask, controllable_mask,
                      outside_count, slice_boundary)

CONTROLLERS = ("none", "lqr", "lqr-bryson", "place")


def make_core(model="unsteady", alpha=40.0, inputs="tv,aileron", rate_limits=True, aero=None):
    """The noise-free batched env that region maps fly."""
    from ..env import BatchedLatDir
    kw = {"aero": aero} if aero is not None else {"model": model}
    return BatchedLatDir(alpha0=alpha, inputs=inputs, rate_limits=rate_limits, **kw)


def make_policy(name: str, core):
    """A classical controller by name, designed on the core's model and inputs."""
    from agents.linear import LQRPolicy, PolePlacementPolicy
    if name == "lqr":
        return LQRPolicy(core)
    if name == "lqr-bryson":
        return LQRPolicy(core, weights="bryson")
    if name == "place":
        return PolePlacementPolicy(core)
    if name == "none":
        return ZeroPolicy(core.act_dim)
    raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLERS)}")


def run_regions(alpha=40.0, model="unsteady", controller="lqr", inputs="tv,aileron", slice_="beta,p",
                grid=41, rate_limits=True, bounds=None, return_masks=False):
    """One ``highalpha regions`` case in the JSON shape of DESIGN.md."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; allowed: {', '.join(CONTROLLERS)}")
    core = make_core(model, alpha, inputs, rate_limits)
    sl = Slice.make(slice_, bounds, grid, core.state_names)
    ctrl = controllable_mask(core.dyn, sl, inputs, rate_limits)
    att = attraction_mask(make_policy(controller, core), core, sl)
    out = {"alpha": float(alpha), "model": model, "controller": controller,
           "inputs": inputs.split(","), "slice": list(sl.names), "bounds": sl.bounds_json(),
           "grid": sl.grid, "rate_limits": bool(rate_limits),
           "controllable_fraction": float(ctrl.mean()), "attraction_fraction": float(att.mean()),
           "attracted_outside_controllable": outside_count(att, ctrl, sl.grid)}
    return (out, sl, ctrl, att) if return_masks else out


def _boundary(ax, dyn, sl, inputs, rate_limits, label, **kw):
    """The region's boundary polygon in the slice (exact radial function along 180 rays)."""
    B, u_max, rate = _limits(dyn, inputs, rate_limits)
    poly = slice_boundary(RateLimitedRegion(dyn.A, B, u_max, rate), dyn, sl)
    if poly is not None:
        poly = np.vstack([poly, poly[:1]])
        ax.plot(poly[:, 0], poly[:, 1], label=label, **kw)
    (x0, x1), (y0, y1) = sl.bounds
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)


def _draw(ax, sl, mask, **kw):
    a, b = sl.axes_deg()
    ax.contour(a, b, mask.reshape(sl.grid, sl.grid).astype(float), levels=[0.5], **kw)


def _fill(ax, sl, mask, color, label):
    a, b = sl.axes_deg()
    ax.contourf(a, b, mask.reshape(sl.grid, sl.grid).astype(float), levels=[0.5, 1.5], colors=[color], alpha=0.35)
    ax.plot([], [], "s", color=color, alpha=0.5, label=label)


def _label(ax, sl):
    unit = {"beta": "β [deg]", "p": "p [deg/s]", "r": "r [deg/s]", "phi": "φ [deg]"}
    ax.set_xlabel(unit[sl.names[0]])
    ax.set_ylabel(unit[sl.names[1]])
    ax.grid(alpha=0.3)


def plot_slice(path, out, sl, ctrl, att):
    """One slice: the controllability boundary and the controller's attraction region."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    _fill(ax, sl, att, "tab:blue", f"attraction, {out['controller']} ({out['attraction_fraction']:.0%})")
    _draw(ax, sl, ctrl, colors="k", linewidths=2)
    ax.plot([], [], "k-", label=f"controllable ({out['controllable_fraction']:.0%})")
    _label(ax, sl)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"{out['model']}, α0 = {out['alpha']:g}°, inputs {'+'.join(out['inputs'])}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_fig10(path, alpha=40.0, model="unsteady", grid=41):
    """The paper's Fig. 10: effect of thrust vectoring and of its rate limit on the controllable
    region, and the LQR and pole-placement attraction regions, in the (β, p) and (β, r) slices."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    core = make_core(model, alpha)
    sp = Slice.make("beta,p", None, grid)
    sr = Slice.make("beta,r", None, grid)
    both = controllable_mask(core.dyn, sp, "tv,aileron", True)
    ail = controllable_mask(core.dyn, sp, "aileron", True)
    ax = axes[0, 0]
    _boundary(ax, core.dyn, sp, "tv,aileron", True, f"δ_Tψ + δ_a ({both.mean():.0%} of the slice)", color="k", lw=2)
    _boundary(ax, core.dyn, sp, "aileron", True, f"δ_a only ({ail.mean():.0%})", color="tab:red", lw=2, ls="--")
    ax.set_title("(a) effect of thrust vectoring, (β, p)")
    # with thrust vectoring the region reaches far beyond the departure envelope: a wide slice
    wide = Slice.make("beta,r", [(-600, 600), (-450, 450)], grid)
    amp = controllable_mask(core.dyn, wide, "tv,aileron", False)
    rated = controllable_mask(core.dyn, wide, "tv,aileron", True)
    ax = axes[0, 1]
    _boundary(ax, core.dyn, wide, "tv,aileron", False, "amplitude limits only", color="tab:gray", lw=2, ls="--")
    _boundary(ax, core.dyn, wide, "tv,aileron", True,
              f"with 50°/s rate limits ({rated.sum() / amp.sum():.0%} of the area)", color="k", lw=2)
    (b0, b1), (r0, r1) = sr.bounds
    ax.plot([b0, b1, b1, b0, b0], [r0, r0, r1, r1, r0], ":", color="tab:blue", label="departure envelope")
    ax.set_title("(b) effect of the rate limit, (β, r), wide slice")
    rated = controllable_mask(core.dyn, sr, "tv,aileron", True)
    for ax, sl, ctrl, tag in ((axes[1, 0], sp, both, "(c)"), (axes[1, 1], sr, rated, "(d)")):
        for name, color in (("lqr-bryson", "tab:green"), ("lqr", "tab:blue"), ("place", "tab:orange")):
            att = attraction_mask(make_policy(name, core), core, sl)
            _fill(ax, sl, att, color, f"attraction, {name} ({att.mean():.0%})")
        _draw(ax, sl, ctrl, colors="k", linewidths=2)
        ax.plot([], [], "k-", label=f"controllable ({ctrl.mean():.0%})")
        ax.set_title(f"{tag} LQR vs pole placement, ({', '.join('β' if n == 'beta' else n for n in sl.names)})")
    for ax, sl in zip(axes.flat, (sp, wide, sp, sr)):
        _label(ax, sl)
        ax.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"Controllability and attraction regions, {model} model, α0 = {alpha:g}°")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _cmd(args):
    if args.fig10:
        plot_fig10(args.fig10, args.alpha, args.model, args.grid)
        print(f"wrote {args.fig10}")
        return 0
    out, sl, ctrl, att = run_regions(args.alpha, args.model, args.controller, args.inputs, args.slice,
                                     args.grid, args.rate_limits == "on", return_masks=True)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"{out['model']} model, alpha0 = {out['alpha']:g} deg, inputs {out['inputs']}, "
              f"slice {out['slice']} on a {sl.grid}x{sl.grid} grid, rate limits {args.rate_limits}")
        print(f"  controllable fraction            {out['controllable_fraction']:.3f}")
        print(f"  attraction fraction ({out['controller']:>5})     {out['attraction_fraction']:.3f}")
        print(f"  attracted outside controllable   {out['attracted_outside_controllable']}")
    if args.plot:
        plot_slice(args.plot, out, sl, ctrl, att)


def register(sub):
    p = sub.add_parser("regions", help="controllability and attraction regions (paper Fig. 10-11)",
                       description="Open-loop controllable region and a controller's attraction "
                                   "region in a 2-D slice of the state space (other states zero).")
    p.add_argument("--alpha", type=float, default=40.0, metavar="DEG")
    p.add_argument("--model", choices=MODELS, default="unsteady")
    p.add_argument("--controller", choices=CONTROLLERS, default="lqr")
    p.add_argument("--inputs", choices=tuple(k for k in INPUTS if k != "tv"), default="tv,aileron")
    p.add_argument("--slice", default="beta,p", help="two of beta,p,r,phi (default beta,p)")
    p.add_argument("--grid", type=int, default=41, help="lattice points per axis, >= 3")
    p.add_argument("--rate-limits", choices=("on", "off"), default="on")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="F.png")
    p.add_argument("--fig10", metavar="F.png", help="draw the paper's Fig. 10 composite instead")
    p.set_defaults(func=_cmd)
