"""heap_figures.py: what Fig. 3 and the rheology figure draw, their tables and their files.

Written against the survivors of scripts/mutation_test.py (docs/mutation.md).  Where the expected
values come from:

* docs/heap.md ("Regenerating the figures", "Closed form compared with exact-G"): the file names, the
  panels (closed form solid, exact-G dashed, the (57) limit a vertical line; H/d from (50) against the
  Jop et al. (2005) law), the rheology curve from nu = 0.49 up to L = 100 d with marks at L = d
  (I = 0.58), 20 d (I = 1.5e-4, S/p = 0.13) and 40 d (I = 2.3e-5, S/p = 0.092), the largest
  closed-form/exact-G difference 0.2415 at the (57) limit and 1.7e-5 at the grid point nearest alpha;
* closed forms: eq. (50) H/W = (tan theta - alpha)/mu_w, the measured law tan theta = mu_s + mu_w h/W,
  Jop et al.'s (2006) mu(I), eq. (24) for L (heap.py, rheology.py docstrings);
* the PNG's pixel size is figsize x dpi (heap_figures saves at dpi = 150; figsize 11 x 4.6 and 11 x 4.4 in).

numpy's Gauss-Legendre nodes are cached for this file (the same arrays; leggauss's eigenvalue solve is
most of the time of a heap solve), so Fig. 3's 700 solves take 0.2 s.
"""
from __future__ import annotations

import functools
import math
import struct
import warnings
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from kinetic_bvp.scenes.heap import theory as heap  # noqa: E402
from kinetic_bvp.scenes.heap import figures as hf  # noqa: E402
from kinetic_bvp.io import files as kio  # noqa: E402
from kinetic_bvp.physics import rheology as rh  # noqa: E402

E, C, MU_W, ALPHA = 0.6, 0.5, 0.25, 0.40        # the paper's heap material (docs/heap.md)
TMAX = float(heap.tan_theta_max(E))


def png_size(path):
    """(width, height) from the IHDR chunk: bytes 16-24 of a PNG."""
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


@pytest.fixture(scope="module")
def mp():
    with pytest.MonkeyPatch.context() as m:
        orig = np.polynomial.legendre.leggauss

        @functools.lru_cache(maxsize=None)
        def cached(n):
            x, w = orig(n)
            x.setflags(write=False)
            w.setflags(write=False)
            return x, w
        m.setattr(np.polynomial.legendre, "leggauss", cached)
        yield m


def _draw(mp, func, *args, **kw):
    """Call a figure function; return (result, figure, savefig options); the figure must be closed."""
    got = []
    orig = kio.atomic_savefig

    def spy(fig, path, **k):
        got.append((fig, k))
        orig(fig, path, **k)
    mp.setattr(kio, "atomic_savefig", spy)
    before = set(plt.get_fignums())
    try:
        with warnings.catch_warnings(record=True) as caught:      # a figure is drawn without warnings
            warnings.simplefilter("always")
            res = func(*args, **kw)
    finally:
        mp.setattr(kio, "atomic_savefig", orig)
    assert set(plt.get_fignums()) == before, "a figure was left open"
    assert [str(w.message) for w in caught] == []
    (fig, k), = got
    return res, fig, k


@pytest.fixture(scope="module")
def fig3(mp, tmp_path_factory):
    return _draw(mp, hf.figure3, tmp_path_factory.mktemp("fig3"))


@pytest.fixture(scope="module")
def rheo(mp, tmp_path_factory):
    return _draw(mp, hf.rheology_figure, tmp_path_factory.mktemp("rheo"))


def _xy(line):
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def _vertical_at(ax):
    return sorted(float(ln.get_xdata()[0]) for ln in ax.lines
                  if len(ln.get_xdata()) == 2 and ln.get_xdata()[0] == ln.get_xdata()[1])


def _curves(ax):
    return [ln for ln in ax.lines if len(ln.get_xdata()) > 2]


def _nan_equal(a, b):
    return np.array_equal(np.asarray(a, float), np.asarray(b, float), equal_nan=True)


# ---------------------------------------------------------------------------
# Fig. 3
# ---------------------------------------------------------------------------
def test_figure3_file_and_pixel_size(fig3):
    res, fig, kw = fig3
    assert Path(res.path).name == "fig3_heap_flow_rate.png"      # docs/heap.md
    assert png_size(res.path) == (round(11.0 * 150), round(4.6 * 150))
    assert {r["width_over_d"] for r in res.rows} == set(heap.FIGURE3_WIDTHS) == {20.0, 100.0, 600.0}
    assert not [p for p in Path(res.path).parent.iterdir() if p.suffix == ".tmp"]


def test_figure3_left_panel_flow_rate(fig3):
    res, fig, _ = fig3
    ax_q, ax_h = fig.axes
    curves = _curves(ax_q)
    assert len(curves) == 2 * 3 and ax_q.get_yscale() == "log"
    colors = []
    for k, W in enumerate(heap.FIGURE3_WIDTHS):
        sel = [r for r in res.rows if r["width_over_d"] == W]
        solid, dashed = curves[2 * k], curves[2 * k + 1]
        t = [r["tan_theta"] for r in sel]
        assert solid.get_linestyle() == "-" and dashed.get_linestyle() == "--"      # docs/heap.md
        assert _nan_equal(_xy(solid)[0], t) and _nan_equal(_xy(solid)[1], [r["flow_rate_closed_form"] for r in sel])
        assert _nan_equal(_xy(dashed)[0], t) and _nan_equal(_xy(dashed)[1], [r["flow_rate_exact_G"] for r in sel])
        assert solid.get_color() == dashed.get_color()          # one colour per width
        colors.append(solid.get_color())
    assert len(set(colors)) == 3
    # the (57) limit and alpha as vertical lines, each labelled at its foot or top
    assert _vertical_at(ax_q) == pytest.approx(sorted([ALPHA, TMAX]), rel=1e-15)
    texts = {t.get_text().strip(): t.get_position()[0] for t in ax_q.texts}
    assert texts["(57)"] == pytest.approx(TMAX) and texts[r"$\alpha$"] == pytest.approx(ALPHA)
    assert len(ax_q.get_legend().get_texts()) == 6
    assert "tan" in ax_q.get_xlabel() and ax_q.get_ylabel().startswith("$q")
    title = ax_q.get_title()
    assert all(s in title for s in ("e = 0.6", "c = 0.5", "= 0.25", "= 0.4"))
    # every tan(theta) of the table is inside the axis
    lo, hi = ax_q.get_xlim()
    assert lo < min(r["tan_theta"] for r in res.rows) and hi >= max(r["tan_theta"] for r in res.rows)


def test_figure3_right_panel_depth(fig3):
    res, fig, _ = fig3
    ax_q, ax_h = fig.axes
    curves = _curves(ax_h)
    assert len(curves) == 2 * 3 and ax_h.get_yscale() == "log"
    for k, W in enumerate(heap.FIGURE3_WIDTHS):
        sel = [r for r in res.rows if r["width_over_d"] == W]
        model, law = curves[2 * k], curves[2 * k + 1]
        assert model.get_linestyle() == "-" and law.get_linestyle() == ":" and model.get_color() == law.get_color()
        t = np.array([r["tan_theta"] for r in sel])
        H = _xy(model)[1]
        inside = (t > ALPHA) & (t <= TMAX * (1 + 1e-12))
        assert np.allclose(H[inside], W * (t[inside] - ALPHA) / MU_W, rtol=1e-12)       # eq. (50)
        assert np.allclose(_xy(law)[1], W * (t - heap.MU_S_JOP) / MU_W, rtol=1e-12)     # Jop et al. (2005)
    assert _vertical_at(ax_h) == pytest.approx(sorted([ALPHA, TMAX]), rel=1e-15)
    assert len(ax_h.get_legend().get_texts()) == 6
    assert ax_h.get_ylabel() == "$H/d$" and "tan" in ax_h.get_xlabel() and "0.25" in ax_h.get_title()
    lo, hi = ax_h.get_xlim()
    assert lo < heap.MU_S_JOP and hi >= max(r["tan_theta"] for r in res.rows)


def test_figure3_takes_the_material_and_walls_it_is_given(mp, tmp_path):
    e, c, mu_w, alpha, W = 0.7, 0.4, 0.3, 0.38, 30.0
    tmax = float(heap.tan_theta_max(e))
    res, fig, kw = _draw(mp, hf.figure3, tmp_path, widths=[W], filename="mine.png", n_points=12, mu_w=mu_w,
                         alpha=alpha, restitution=e, chain_constant=c)
    assert res.path == str(tmp_path / "mine.png") and png_size(res.path) == (1650, 690)
    ax_q, ax_h = fig.axes
    assert _vertical_at(ax_q) == _vertical_at(ax_h) == pytest.approx([alpha, tmax], rel=1e-15)
    assert all(s in ax_q.get_title() for s in ("e = 0.7", "c = 0.4", "= 0.3", "= 0.38"))
    assert "0.3" in ax_h.get_title()
    t, H = _xy(_curves(ax_h)[0])
    ok = np.isfinite(H)
    assert ok.sum() >= 12 and np.allclose(H[ok], W * (t[ok] - alpha) / mu_w, rtol=1e-12)      # eq. (50)
    assert all(r["tan_theta_max"] == tmax for r in res.rows)


def test_figure3_rows_model_range_grid_and_laws(mp):
    rows = hf.figure3_rows()
    assert {r["width_over_d"] for r in rows} == {20.0, 100.0, 600.0}
    for W in heap.FIGURE3_WIDTHS:
        sel = [r for r in rows if r["width_over_d"] == W]
        t = np.array([r["tan_theta"] for r in sel])
        assert np.all(np.diff(t) > 0)
        for r in sel:
            assert r["inclination_deg"] == pytest.approx(math.degrees(math.atan(r["tan_theta"])), rel=1e-14)
            assert r["tan_theta_max"] == TMAX
            inside = ALPHA < r["tan_theta"] <= TMAX * (1 + 1e-12)
            for k in ("H_over_d", "U_closed_form", "flow_rate_closed_form", "U_exact_G", "flow_rate_exact_G"):
                assert math.isfinite(r[k]) is inside, (k, r["tan_theta"])
            # the measured law from mu_s on: h = W (tan - mu_s)/mu_w, 0 at tan = mu_s
            assert r["h_over_d_jop2005"] == pytest.approx(W * (r["tan_theta"] - heap.MU_S_JOP) / MU_W,
                                                          rel=1e-12, abs=1e-12)
        assert t[0] == heap.MU_S_JOP and sel[0]["h_over_d_jop2005"] == 0.0
        model = [r for r in sel if math.isfinite(r["H_over_d"])]
        # the model reaches the (57) limit, where the closed form is highest above exact-G: 0.2415
        top = model[-1]
        assert top["tan_theta"] == pytest.approx(TMAX, rel=1e-14)
        d = [abs(r["flow_rate_exact_G"] / r["flow_rate_closed_form"] - 1) for r in model]
        assert max(d) == d[-1] and round(d[-1], 4) == 0.2415
        assert top["flow_rate_closed_form"] > top["flow_rate_exact_G"]
        # and the grid is denser near alpha: 1.7e-5 at the grid point nearest alpha (docs/heap.md)
        assert 1.65e-5 <= d[0] < 1.75e-5
        tm = np.array([r["tan_theta"] for r in model])
        assert len(tm) >= 160 and tm[1] - tm[0] < tm[-1] - tm[-2]


def test_figure3_rows_n_points_model_points_and_range(mp):
    # with mu_s above the (57) limit the measured law's points lie outside the model's range, so the
    # model values are exactly the n_points model points
    rows = hf.figure3_rows(widths=[50], n_points=20, mu_s=0.59, tan_theta_upper=0.65)
    model = [r for r in rows if math.isfinite(r["H_over_d"])]
    assert len(model) == 20 and model[-1]["tan_theta"] == pytest.approx(TMAX, rel=1e-14)
    assert all(r["tan_theta"] > ALPHA for r in model)
    assert max(r["tan_theta"] for r in rows) == pytest.approx(0.65, rel=1e-14)
    law = [r for r in rows if math.isfinite(r["h_over_d_jop2005"])]
    assert law[0]["tan_theta"] == 0.59 and all(r["tan_theta"] >= 0.59 for r in law)
    # below mu_s the law is masked (NaN), never negative
    assert all(math.isnan(r["h_over_d_jop2005"]) for r in rows if r["tan_theta"] < 0.59)
    # an upper end below the (57) limit: the table ends at the limit
    rows = hf.figure3_rows(widths=[50], n_points=6, tan_theta_upper=0.5)
    assert max(r["tan_theta"] for r in rows) == pytest.approx(TMAX, rel=1e-14)


def test_figure3_rows_no_model_value_at_or_below_alpha(mp):
    # a law grid that starts at alpha itself: no flow there (H/W = 0)
    rows = hf.figure3_rows(widths=[50], n_points=8, mu_s=ALPHA)
    at = [r for r in rows if r["tan_theta"] == ALPHA]
    assert at and all(math.isnan(r["H_over_d"]) and r["h_over_d_jop2005"] == 0.0 for r in at)


# ---------------------------------------------------------------------------
# Rheology figure
# ---------------------------------------------------------------------------
def test_G_at_chain_length_inverts_eq24():
    for e, c in ((0.6, 0.5), (0.8, 0.3)):
        for L in (1.0, 20.0, 40.0, 100.0):
            assert float(rh.chain_length_core(e, c, hf.G_at_chain_length(L, e, c))) == pytest.approx(L, rel=1e-12)
    assert hf.G_at_chain_length(20.0) == pytest.approx(hf.G_at_chain_length(20.0, E, C), rel=0)


def test_rheology_rows_curve_and_the_documented_marks():
    rows = hf.rheology_rows()
    curve = [r for r in rows if not r["marker"]]
    marks = {r["marker"]: r for r in rows if r["marker"]}
    # from the branch switch nu = 0.49 up to L = 100 d (docs/heap.md)
    assert curve[0]["solid_fraction"] == pytest.approx(0.49, rel=1e-9)
    assert curve[-1]["chain_length_over_d"] == pytest.approx(100.0, rel=1e-9)
    L = [r["chain_length_over_d"] for r in curve]
    assert L == sorted(L)
    assert set(marks) == {"L = 1 d", "L = 20 d", "L = 40 d"}
    # docs/heap.md: I = 0.58 at L = d, I = 1.5e-4 and S/p = 0.13 at 20 d, I = 2.3e-5 and S/p = 0.092 at 40 d
    assert float(f"{marks['L = 1 d']['inertial_number']:.2g}") == 0.58
    assert float(f"{marks['L = 20 d']['inertial_number']:.2g}") == 1.5e-4
    assert float(f"{marks['L = 20 d']['stress_ratio']:.2g}") == 0.13
    assert float(f"{marks['L = 40 d']['inertial_number']:.2g}") == 2.3e-5
    assert float(f"{marks['L = 40 d']['stress_ratio']:.2g}") == 0.092
    for r in rows:       # mu(I) = mu_s + (mu_2 - mu_s)/(I0/I + 1), tan 20.9 deg, tan 32.76 deg, I0 = 0.279
        mu_s, mu_2 = math.tan(math.radians(20.9)), math.tan(math.radians(32.76))
        assert r["mu_jop2006"] == pytest.approx(mu_s + (mu_2 - mu_s) / (0.279 / r["inertial_number"] + 1), rel=1e-12)
    assert len([r for r in hf.rheology_rows(n_points=50, chain_lengths=(30.0,)) if not r["marker"]]) == 50


def test_rheology_figure_file_panels_and_marks(rheo):
    res, fig, kw = rheo
    assert Path(res.path).name == "rheology_mu_I.png"            # docs/heap.md
    assert png_size(res.path) == (round(11.0 * 150), round(4.4 * 150))
    curve = [r for r in res.rows if not r["marker"]]
    marks = [r for r in res.rows if r["marker"]]
    assert [m["marker"] for m in marks] == ["L = 1 d", "L = 20 d", "L = 40 d"]     # the defaults 20 d, 40 d
    ax_s, ax_n = fig.axes
    I = [r["inertial_number"] for r in curve]
    model_s, jop = _curves(ax_s)
    assert _nan_equal(_xy(model_s)[0], I) and _nan_equal(_xy(model_s)[1], [r["stress_ratio_eq28"] for r in curve])
    x, y = _xy(jop)                   # mu(I) over the model's range of I and up to I = 1
    assert x[0] <= min(I) and x[-1] >= max(I) and x[-1] == pytest.approx(1.0)
    assert np.allclose(y, heap.jop2006_friction(x), rtol=1e-12)
    (span,) = ax_s.patches             # the heap range alpha <= S/p <= (57)
    assert (span.get_y(), span.get_y() + span.get_height()) == pytest.approx((ALPHA, TMAX), rel=1e-12)
    (model_n,) = _curves(ax_n)
    assert _nan_equal(_xy(model_n)[0], I) and _nan_equal(_xy(model_n)[1], [r["solid_fraction"] for r in curve])
    levels = sorted(float(ln.get_ydata()[0]) for ln in ax_n.lines
                    if len(ln.get_ydata()) == 2 and ln.get_ydata()[0] == ln.get_ydata()[1])
    assert levels == [0.49, 0.60]
    for ax, key in ((ax_s, "stress_ratio"), (ax_n, "solid_fraction")):
        pts = [ln for ln in ax.lines if len(ln.get_xdata()) == 1]
        assert [(float(p.get_xdata()[0]), float(p.get_ydata()[0])) for p in pts] == \
               [(m["inertial_number"], m[key]) for m in marks]
        assert len({p.get_marker() for p in pts}) == len(marks)
        assert len(ax.get_legend().get_texts()) == 3 + len(marks)
        assert ax.get_xlabel().startswith("$I") and ax.get_xscale() == "log"
        lo, hi = ax.get_ylim()          # every curve and mark is inside the axis
        ydata = np.concatenate([_xy(ln)[1] for ln in ax.lines if len(ln.get_xdata()) != 2 or key == "stress_ratio"])
        assert lo <= np.nanmin(ydata) and np.nanmax(_xy(_curves(ax)[0])[1]) <= hi
    assert ax_s.get_ylabel() == "$S/p$" and ax_n.get_ylabel() == r"$\nu$"
    lo, hi = ax_n.get_ylim()
    assert lo < 0.49 and hi > 0.60               # both reference lines are shown


def test_rheology_figure_marks_many_chain_lengths_and_takes_the_material(mp, tmp_path):
    lengths = (5.0, 10.0, 20.0, 30.0, 40.0, 60.0)
    res, fig, _ = _draw(mp, hf.rheology_figure, tmp_path, chain_lengths=lengths, filename="r.png",
                        restitution=0.7, alpha=0.35)
    assert res.path == str(tmp_path / "r.png")
    marks = [r for r in res.rows if r["marker"]]
    assert [m["marker"] for m in marks] == ["L = 1 d"] + [f"L = {L:g} d" for L in lengths]
    ax_s, ax_n = fig.axes
    assert len([ln for ln in ax_s.lines if len(ln.get_xdata()) == 1]) == 7
    (span,) = ax_s.patches
    assert (span.get_y(), span.get_y() + span.get_height()) == pytest.approx((0.35, float(heap.tan_theta_max(0.7))),
                                                                             rel=1e-12)
    assert "e = 0.7" in ax_s.lines[0].get_label()


# ---------------------------------------------------------------------------
# write_rows_csv
# ---------------------------------------------------------------------------
def test_write_rows_csv_header_of_the_first_row_crlf_and_atomic(tmp_path):
    p = tmp_path / "one.csv"
    assert hf.write_rows_csv([{"a": 1.5, "b": "x"}], p) == p
    assert p.read_bytes() == b"a,b\r\n1.5,x\r\n"
    hf.write_rows_csv([{"b": 1, "a": 2}, {"b": 3, "a": 4}], p)
    assert p.read_bytes() == b"b,a\r\n1,2\r\n3,4\r\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["one.csv"]


# ---------------------------------------------------------------------------
# Readability of the log axes, and one style for the panels of both figures
# ---------------------------------------------------------------------------
def _grid_alphas(ax):
    lines = ax.get_xgridlines() + ax.get_ygridlines()
    assert lines and all(ln.get_visible() for ln in lines), "no grid"
    return {ln.get_alpha() for ln in lines}


def test_log_axes_have_a_faint_grid_and_do_not_run_decades_below_the_data_that_matter(fig3, rheo):
    _, f3, _ = fig3
    _, fr, _ = rheo
    ax_q, ax_h = f3.axes
    # every panel of both heap figures: major and minor grid lines, equally faint
    alphas = set()
    for ax in f3.axes + fr.axes:
        alphas |= _grid_alphas(ax)
        minor = ax.xaxis.get_minor_ticks() + ax.yaxis.get_minor_ticks()       # the log axis' decades
        assert any(t.gridline.get_visible() for t in minor)
    assert len(alphas) == 1 and 0 < alphas.pop() < 1
    # q and H vanish at alpha: the log axes stop at q = 1e-2 (where the alpha label sits, at the
    # bottom) and at a fraction of a grain, instead of running down to the table's 1e-5
    alpha_label = next(t for t in ax_q.texts if "alpha" in t.get_text())
    assert alpha_label.get_position()[1] == ax_q.get_ylim()[0]
    assert ax_q.get_ylim()[0] >= 1e-3 and 0.1 <= ax_h.get_ylim()[0] < 1.0
    # the two panels of a figure are titled alike
    assert ax_q.title.get_fontsize() == ax_h.title.get_fontsize()
    ax_s, ax_n = fr.axes
    flat = [ln for ln in ax_n.lines if len(ln.get_ydata()) == 2 and ln.get_ydata()[0] == ln.get_ydata()[1]]
    assert len(flat) == 2 and flat[0].get_linewidth() == flat[1].get_linewidth()     # nu = 0.49 and 0.60
    assert {ln.get_linestyle() for ln in flat} == {"-.", ":"}


def test_figure3_of_a_one_point_table(mp, tmp_path):
    # n_points = 1: the model at the (57) limit only, and no point of the measured law
    res, fig, _ = _draw(mp, hf.figure3, tmp_path, widths=[100], n_points=1)
    (row,) = res.rows
    assert row["tan_theta"] == pytest.approx(TMAX, rel=1e-14)
    assert row["H_over_d"] == pytest.approx(100 * (TMAX - ALPHA) / MU_W, rel=1e-12)      # eq. (50)
    assert png_size(res.path) == (1650, 690)
