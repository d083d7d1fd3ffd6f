"""Figures: per-case profiles, the paper's Fig. 1 (U vs H) and Fig. 2 (nu profiles).

Only converged, verified solutions are ever plotted.
"""
from __future__ import annotations


import numpy as np
from matplotlib.figure import Figure

from ...io import files as io
from ...physics import reference as ref


def _subplots(*args, figsize, **kw):
    """(figure, axes) as ``pyplot.subplots`` gives them, on a bare ``Figure`` (saved through the Agg
    canvas): pyplot's import and backend machinery were 0.3-0.6 s of a ``kinetic-bvp run`` process
    (issue 16, Fig. 1 end to end), and no figure here is ever shown."""
    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kw)

STYLES = {22.0: ("-.", "^", "tab:green"), 25.0: ("--", "s", "tab:orange"), 28.0: ("-", "o", "tab:blue")}


def profile_figure(sol, path):
    """u, nu, T and L/d against y/d for one converged solution."""
    if not sol.converged:
        raise ValueError("refusing to plot an unconverged solution")
    pr = sol.profiles
    fig, ax = _subplots(1, 4, figsize=(12, 3.6), sharey=True)
    y = pr["y_over_d"]
    for a, key, lab in zip(ax, ("u", "nu", "T", "L_over_d"),
                           (r"$u/(gd)^{1/2}$", r"$\nu$", r"$T/(gd)$", r"$L/d$")):
        a.plot(pr[key], y, "k-")
        a.set_xlabel(lab)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("y/d")
    fig.suptitle(f"{sol.inclination_deg:g} deg, hold-up {sol.holdup:g} d: H/d = {sol.H:.4g}, "
                 f"U/(gd)^1/2 = {sol.U:.4g}")
    fig.tight_layout()
    io.atomic_savefig(fig, path, dpi=90)


def _style(angle):
    """Line style, symbol and colour of an inclination: the paper's three, else one fixed colour
    per whole degree (so an angle's model line and flow-rule symbols share it)."""
    return STYLES.get(float(angle), ("-", "o", f"C{int(round(float(angle))) % 10}"))


def figure1(solutions_by_angle: dict, path):
    """Fig. 1: U/(g d)^1/2 vs H/d, model lines and Pouliquen's flow rule (symbols)."""
    fig, ax = _subplots(figsize=(6, 4.5))
    for angle, sols in sorted(solutions_by_angle.items()):
        ok = sorted([s for s in sols if s.converged], key=lambda s: s.H)
        if not ok:
            continue
        ls, mk, col = _style(angle)
        H = np.array([s.H for s in ok])
        U = np.array([s.U for s in ok])
        ax.plot(H, U, ls, color=col, label=f"model, {angle:g}$^\\circ$")
        Hd = np.linspace(1, H.max(), 14)
        Ud = ref.pouliquen_velocity(Hd, angle)
        ax.plot(Hd, Ud, mk, color=col, mfc="none", label=f"Pouliquen flow rule, {angle:g}$^\\circ$")
    ax.set_xlabel("H/d")
    ax.set_ylabel(r"$U/(gd)^{1/2}$")
    ax.set_title("Fig. 1: e = 0.60, c = 0.50, $\\psi = \\pi/3$")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    io.atomic_savefig(fig, path, dpi=110)
    return path


def figure2(solutions_by_angle: dict, path, per_angle: int = 4):
    """Fig. 2: nu vs y/d for several depths at each angle."""
    angles = sorted(solutions_by_angle)
    fig, axes = _subplots(1, len(angles), figsize=(4 * len(angles), 4.2), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, angle in zip(axes, angles):
        ok = sorted([s for s in solutions_by_angle[angle] if s.converged], key=lambda s: s.H)
        if ok:
            idx = np.unique(np.linspace(0, len(ok) - 1, min(per_angle, len(ok))).round().astype(int))
            ls, _, col = _style(angle)
            for i in idx:
                s = ok[i]
                ax.plot(s.profiles["nu"], s.profiles["y_over_d"], ls, color=col)
                ax.annotate(f"H/d={s.H:.3g}", (s.profiles["nu"][-1], s.H), fontsize=7)
        ax.set_title(f"{angle:g}$^\\circ$")
        ax.set_xlabel(r"$\nu$")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("y/d")
    fig.suptitle("Fig. 2: volume fraction profiles")
    fig.tight_layout()
    io.atomic_savefig(fig, path, dpi=110)
    return path


def overview_figure(solutions, path, title: str = ""):
    """u, nu and T against y/d for the converged solutions of one case file, one line per case
    (the overview ``kinetic-bvp run`` writes instead of one figure per case)."""
    ok = sorted([s for s in solutions if s.converged], key=lambda s: (s.inclination_deg, s.holdup))
    if not ok:
        raise ValueError("refusing to draw an overview without a converged solution")
    fig, ax = _subplots(1, 3, figsize=(11, 3.8), sharey=False)
    for s in ok:
        pr = s.profiles
        lab = f"{s.inclination_deg:g} deg, hold-up {s.holdup:g}"
        for a, key in zip(ax, ("u", "nu", "T")):
            a.plot(pr[key], pr["y_over_d"], "-", lw=1, label=lab)
    for a, lab in zip(ax, (r"$u/(gd)^{1/2}$", r"$\nu$", r"$T/(gd)$")):
        a.set_xlabel(lab)
        a.grid(alpha=0.3)
    ax[0].set_ylabel("y/d")
    if len(ok) <= 12:
        ax[0].legend(fontsize=7)
    fig.suptitle(f"{title}: {len(ok)} converged case(s)" if title else f"{len(ok)} converged case(s)")
    # fixed margins for this fixed layout: tight_layout measured every text's extent, 0.35 s of the
    # 0.8 s this figure took in each Fig. 1 process
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.14, top=0.89, wspace=0.2)
    io.atomic_savefig(fig, path, dpi=90)
    return path

