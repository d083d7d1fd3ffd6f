"""Figures of the heap-flow theory and of the local rheology.

* :func:`figure3`: the paper's Fig. 3, q/(d (g d cos theta)^1/2) against tan(theta)
  for three channel widths (closed form (55)-(56) solid, exact-G integral dashed),
  the limit (57) as a vertical line, and beside it H/d against tan(theta), eq. (50),
  with the measured law of Jop, Forterre & Pouliquen (2005).
* :func:`rheology_figure`: nu and S/p against the inertial number I from (26) and
  (28), parametrised by G, with the mu(I) law of Jop, Forterre & Pouliquen (2006)
  and the points where the chain length (24) reaches given lengths.

Both write a PNG atomically (:mod:`kinetic_bvp.io.files`) and return ``FigureResult(path, rows)``, rows being the plotted
numbers as a list of dicts (one CSV row each; see :func:`write_rows_csv`).
"""
from __future__ import annotations

import csv
import io as _io
import math
from pathlib import Path
from typing import NamedTuple

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from . import theory as heap  # noqa: E402
from ...io import files as io  # noqa: E402
from ...physics import rheology as rh  # noqa: E402
from ...physics.constitutive import NU_SWITCH, NU_SINGULAR, radial_G_torquato  # noqa: E402


class FigureResult(NamedTuple):
    """Path of the PNG written and the table of plotted numbers (list of dicts)."""

    path: str
    rows: list


def _save_atomic(fig, path):
    """The figure as a PNG, atomically (:func:`kinetic_bvp.io.files.atomic_savefig`), then closed."""
    try:
        io.atomic_savefig(fig, path, dpi=150)
    finally:
        plt.close(fig)
    return path


def write_rows_csv(rows, path):
    """Write a list of dicts as CSV, atomically (keys of the first row as header)."""
    buf = _io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\r\n")
    writer.writeheader()
    writer.writerows(rows)
    io.atomic_write_text(path, buf.getvalue())
    return path


# ---------------------------------------------------------------------------
# Fig. 3
# ---------------------------------------------------------------------------
def figure3_rows(widths=None, mu_w=heap.MU_W_PAPER, alpha=heap.ALPHA_PAPER,
                 restitution=heap.RESTITUTION_PAPER, chain_constant=heap.CHAIN_CONSTANT_PAPER,
                 mu_s=heap.MU_S_JOP, n_points=160, tan_theta_upper=0.62):
    """Table of Fig. 3: per width and tan(theta), H/d, U and q (closed form and exact-G), and h/d
    of the measured law.  Model values are NaN outside alpha < tan(theta) <= tan_theta_max."""
    widths = heap.FIGURE3_WIDTHS if widths is None else tuple(float(w) for w in widths)
    e, c = restitution, chain_constant
    tmax = float(heap.tan_theta_max(e))
    # denser near alpha, where H and q vanish
    model_grid = alpha + (tmax - alpha) * np.linspace(0.0, 1.0, n_points + 1)[1:] ** 2
    data_grid = np.linspace(mu_s, max(tan_theta_upper, tmax), n_points // 2)
    grid = np.unique(np.concatenate([model_grid, data_grid]))
    nan = float("nan")
    rows = []
    for W in widths:
        for t in grid:
            t = float(t)
            row = dict(width_over_d=W, tan_theta=t, inclination_deg=math.degrees(math.atan(t)),
                       H_over_d=nan, U_closed_form=nan, flow_rate_closed_form=nan,
                       U_exact_G=nan, flow_rate_exact_G=nan,
                       h_over_d_jop2005=float(heap.jop2005_flow_depth(t, W, mu_s, mu_w))
                       if t >= mu_s else nan,
                       tan_theta_max=tmax)
            if alpha < t <= tmax * (1 + 1e-14):
                t_eff = min(t, tmax)
                r = heap.solve_heap(math.degrees(math.atan(t_eff)), W, mu_w, alpha, e, c)
                row.update(H_over_d=r["H_over_d"], U_closed_form=r["U_over_sqrt_gd_cos"],
                           flow_rate_closed_form=r["flow_rate"],
                           U_exact_G=r["U_over_sqrt_gd_cos_exact_G"],
                           flow_rate_exact_G=r["flow_rate_exact_G"])
            rows.append(row)
    return rows


def figure3(outdir, widths=None, filename="fig3_heap_flow_rate.png", **kwargs) -> FigureResult:
    """Write Fig. 3 (q and H/d against tan(theta) for three widths) to outdir; return (path, rows).

    kwargs go to :func:`figure3_rows` (mu_w, alpha, restitution, chain_constant, mu_s, ...).
    """
    rows = figure3_rows(widths, **kwargs)
    widths = sorted({r["width_over_d"] for r in rows})
    tmax = rows[0]["tan_theta_max"]
    alpha = kwargs.get("alpha", heap.ALPHA_PAPER)
    mu_w = kwargs.get("mu_w", heap.MU_W_PAPER)
    mu_s = kwargs.get("mu_s", heap.MU_S_JOP)
    fig, (ax_q, ax_h) = plt.subplots(1, 2, figsize=(11.0, 4.6), constrained_layout=True)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, W in enumerate(widths):
        col = colors[k % len(colors)]
        sel = [r for r in rows if r["width_over_d"] == W]
        t = np.array([r["tan_theta"] for r in sel])
        q = np.array([r["flow_rate_closed_form"] for r in sel])
        qx = np.array([r["flow_rate_exact_G"] for r in sel])
        H = np.array([r["H_over_d"] for r in sel])
        h = np.array([r["h_over_d_jop2005"] for r in sel])
        ax_q.semilogy(t, q, "-", color=col, label=f"W/d = {W:g}, closed form (55)-(56)")
        ax_q.semilogy(t, qx, "--", color=col, label=f"W/d = {W:g}, exact G")
        ax_h.semilogy(t, H, "-", color=col, label=f"W/d = {W:g}, model (50)")
        ax_h.semilogy(t, h, ":", color=col, lw=2,
                      label=f"W/d = {W:g}, Jop et al. (2005) law")
    for ax in (ax_q, ax_h):
        ax.axvline(tmax, color="k", lw=1)
        ax.axvline(alpha, color="0.5", lw=0.8, ls="-.")
        ax.set_xlabel(r"$\tan\theta$")
        ax.set_xlim(mu_s - 0.01, max(r["tan_theta"] for r in rows))
        ax.grid(True, which="both", alpha=0.3)
    ymin_q = 1e-2
    ax_q.set_ylim(ymin_q, None)
    ax_q.text(tmax, ax_q.get_ylim()[1], " (57)", va="top", ha="left", fontsize=8)
    ax_q.text(alpha, ymin_q, r" $\alpha$", va="bottom", ha="left", fontsize=8, color="0.4")
    ax_q.set_ylabel(r"$q / [d\,(g d\cos\theta)^{1/2}]$")
    ax_q.set_title(f"Flow rate (e = {kwargs.get('restitution', heap.RESTITUTION_PAPER)}, "
                   f"c = {kwargs.get('chain_constant', heap.CHAIN_CONSTANT_PAPER)}, "
                   rf"$\mu_w$ = {mu_w}, $\alpha$ = {alpha})", fontsize=9)
    ax_q.legend(fontsize=7, loc="lower right")
    ax_h.set_ylim(0.3, None)
    ax_h.set_ylabel(r"$H/d$")
    ax_h.set_title(rf"Flow depth: model vs $\tan\theta = \mu_s + \mu_w h/W$ "
                   rf"($\mu_s$ = tan 20.9$^\circ$, $\mu_w$ = {mu_w})", fontsize=9)
    ax_h.legend(fontsize=7, loc="lower right")
    path = str(_save_atomic(fig, Path(outdir) / filename))
    return FigureResult(path, rows)


# ---------------------------------------------------------------------------
# Local rheology
# ---------------------------------------------------------------------------
def G_at_chain_length(L_over_d, restitution=heap.RESTITUTION_PAPER,
                      chain_constant=heap.CHAIN_CONSTANT_PAPER):
    """G at which the chain length (24) equals L/d: (24) inverted."""
    ref = rh.chain_length_core(restitution, chain_constant, 1.0)
    return (L_over_d / ref) ** 4.5


def rheology_rows(restitution=heap.RESTITUTION_PAPER, chain_constant=heap.CHAIN_CONSTANT_PAPER,
                  chain_lengths=(20.0, 40.0), n_points=200, L_max=100.0):
    """Table of the rheology figure, parametrised by G from the branch switch nu = 0.49 up to
    the G where L = L_max d: S/p (25), I (27), nu (26), S/p from (28), L (24), mu(I) of
    Jop et al. (2006).  Rows with 'marker' != '' are the marked chain lengths (L = d, the
    (57) point, and ``chain_lengths``)."""
    e, c = restitution, chain_constant
    G_lo = float(radial_G_torquato(NU_SWITCH))
    G_hi = float(G_at_chain_length(L_max, e, c))
    G = np.geomspace(G_lo, G_hi, n_points)
    marks = [1.0] + [float(L) for L in chain_lengths]
    G_marks = np.array([G_at_chain_length(L, e, c) for L in marks])
    labels = [""] * len(G) + [f"L = {L:g} d" for L in marks]
    G_all = np.concatenate([G, G_marks])
    rows = []
    for g, lab in zip(G_all, labels):
        sp = float(rh.stress_ratio_core(e, c, g))
        I = float(rh.inertial_number_core(e, g, sp))
        rows.append(dict(G=float(g), inertial_number=I, stress_ratio=sp,
                         stress_ratio_eq28=float(rh.stress_ratio_from_inertial_number(e, c, I)),
                         solid_fraction=float(rh.solid_fraction_core(e, c, sp)),
                         chain_length_over_d=float(rh.chain_length_core(e, c, g)),
                         mu_jop2006=float(heap.jop2006_friction(I)), marker=lab))
    return rows


def rheology_figure(outdir, chain_lengths=(20.0, 40.0), filename="rheology_mu_I.png",
                    restitution=heap.RESTITUTION_PAPER, chain_constant=heap.CHAIN_CONSTANT_PAPER,
                    alpha=heap.ALPHA_PAPER) -> FigureResult:
    """Write nu(I) and S/p(I) of the dense core, eqs (26) and (28), with Jop et al.'s mu(I);
    mark where L of (24) is d (eq. 57) and each of ``chain_lengths``; return (path, rows)."""
    rows = rheology_rows(restitution, chain_constant, chain_lengths)
    curve = [r for r in rows if not r["marker"]]
    marks = [r for r in rows if r["marker"]]
    I = np.array([r["inertial_number"] for r in curve])
    sp = np.array([r["stress_ratio_eq28"] for r in curve])
    nu = np.array([r["solid_fraction"] for r in curve])
    I_wide = np.geomspace(min(I.min(), 1e-6), 1.0, 300)
    fig, (ax_s, ax_n) = plt.subplots(1, 2, figsize=(11.0, 4.4), constrained_layout=True)
    ax_s.semilogx(I, sp, "-", color="C0", label=f"model, eq. (28) (e = {restitution}, c = {chain_constant})")
    ax_s.semilogx(I_wide, heap.jop2006_friction(I_wide), "--", color="C3",
                  label=r"Jop et al. (2006) $\mu(I)$: tan 20.9$^\circ$, tan 32.76$^\circ$, $I_0$ = 0.279")
    ax_s.axhspan(alpha, float(heap.tan_theta_max(restitution)), color="C2", alpha=0.12,
                 label=r"heap range $\alpha \leq S/p \leq$ (57)")
    ax_n.semilogx(I, nu, "-", color="C0", label="model, eq. (26)")
    ax_n.axhline(NU_SWITCH, color="0.5", ls="-.", lw=0.8, label=r"$\nu$ = 0.49 (branch switch)")
    ax_n.axhline(NU_SINGULAR, color="0.5", ls=":", lw=0.8, label=r"$\nu$ = 0.60 (G singular)")
    for k, m in enumerate(marks):
        mk = "os^vD"[k % 5]
        for ax, key in ((ax_s, "stress_ratio"), (ax_n, "solid_fraction")):
            ax.plot(m["inertial_number"], m[key], mk, color="k", ms=6, mfc="w",
                    label=f"{m['marker']} (eq. 24), I = {m['inertial_number']:.2g}")
    ax_s.set_ylabel(r"$S/p$")
    ax_s.set_ylim(0.0, 0.75)
    ax_n.set_ylabel(r"$\nu$")
    ax_n.set_ylim(0.48, 0.605)
    for ax in (ax_s, ax_n):
        ax.set_xlabel(r"$I = d u' / (p/\rho)^{1/2}$")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    path = str(_save_atomic(fig, Path(outdir) / filename))
    return FigureResult(path, rows)
