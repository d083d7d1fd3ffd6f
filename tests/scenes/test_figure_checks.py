"""figures.py: the saved PNGs (pixel size = figsize x dpi), shared axes, labels and the style of each angle.

Written against the survivors of scripts/mutation_test.py (docs/mutation.md); tests/scenes/test_figure_content.py
checks the plotted numbers.  Expected values: the PNG's width and height (IHDR, bytes 16-24) are
figsize x dpi of each figure function (profile_figure 12 x 3.6 in at 90 dpi, figure1 6 x 4.5 in at
110 dpi, figure2 4 in per angle x 4.2 in at 110 dpi); the solutions are stand-ins with known profiles.
"""
from __future__ import annotations

import struct
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors as mcolors  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from kinetic_bvp.scenes.incline import figures  # noqa: E402
from kinetic_bvp.io import files as kio  # noqa: E402
from test_figure_content import _sol as _content_sol  # noqa: E402


def _sol(angle, hold, converged=True):
    return _content_sol(angle, hold, converged, n=12)      # test_figure_content's stand-in, 12 nodes


def png_size(path):
    data = Path(path).read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


@pytest.fixture
def drawn(monkeypatch):
    """The figures handed to io.atomic_savefig (and really saved); none may stay open."""
    got = []
    orig = kio.atomic_savefig

    def spy(fig, path, **kw):
        got.append(fig)
        orig(fig, path, **kw)
    monkeypatch.setattr(figures.io, "atomic_savefig", spy)
    before = set(plt.get_fignums())
    yield got
    assert set(plt.get_fignums()) == before, "a figure was left open"


def test_profile_figure_png_size_and_shared_depth_axis(drawn, tmp_path):
    p = tmp_path / "profiles.png"
    figures.profile_figure(_sol(25.0, 6.0), p)
    assert png_size(p) == (12 * 90, round(3.6 * 90))
    (fig,) = drawn
    axes = fig.axes
    assert len(axes) == 4
    # one depth axis for the four profiles: labelled once, on the first panel
    assert all(axes[0].get_shared_y_axes().joined(axes[0], a) for a in axes[1:])
    assert [a.get_ylabel() for a in axes] == ["y/d", "", "", ""]
    assert [a.get_xlabel() for a in axes] == [r"$u/(gd)^{1/2}$", r"$\nu$", r"$T/(gd)$", r"$L/d$"]


def test_figure1_png_size_labels_and_one_style_per_paper_angle(drawn, tmp_path):
    p = tmp_path / "fig1.png"
    sols = {a: [_sol(a, h) for h in (4, 8, 12)] for a in (22.0, 25.0, 28.0)}
    assert figures.figure1(sols, p) == p
    assert png_size(p) == (6 * 110, round(4.5 * 110))
    (fig,) = drawn
    (ax,) = fig.axes
    assert ax.get_xlabel() == "H/d" and ax.get_ylabel() == r"$U/(gd)^{1/2}$"
    assert ax.get_title().startswith("Fig. 1: e = 0.60, c = 0.50")
    lines = {ln.get_label(): ln for ln in ax.lines}
    styles = []
    for a in (22.0, 25.0, 28.0):
        model = lines[f"model, {a:g}$^\\circ$"]
        rule = lines[f"Pouliquen flow rule, {a:g}$^\\circ$"]
        # the model line and the flow-rule symbols of one angle have one colour; symbols only
        assert mcolors.same_color(model.get_color(), rule.get_color())
        assert rule.get_linestyle() == "None" and rule.get_marker() not in ("None", "", None)
        styles.append((model.get_linestyle(), rule.get_marker(), mcolors.to_hex(model.get_color())))
    # the three angles are told apart by line style, symbol and colour each
    for k in range(3):
        assert len({s[k] for s in styles}) == 3, styles
    assert [t.get_text() for t in ax.get_legend().get_texts()] == list(lines)


@pytest.mark.parametrize("angles", [(25.0,), (22.0, 25.0, 28.0)])
def test_figure2_png_size_shared_nu_axis_and_labels(drawn, tmp_path, angles):
    p = tmp_path / "fig2.png"
    sols = {a: [_sol(a, h) for h in (3, 6, 9)] for a in angles}
    assert figures.figure2(sols, p) == p
    n = len(angles)
    assert png_size(p) == (4 * n * 110, round(4.2 * 110))
    (fig,) = drawn
    axes = fig.axes
    assert len(axes) == n
    assert all(axes[0].get_shared_x_axes().joined(axes[0], a) for a in axes[1:])
    assert [a.get_xlabel() for a in axes] == [r"$\nu$"] * n
    assert [a.get_ylabel() for a in axes] == ["y/d"] + [""] * (n - 1)
    assert fig._suptitle.get_text() == "Fig. 2: volume fraction profiles"
    # the profiles of one angle share a style, and the angles differ in line style and colour
    looks = []
    for ax in axes:
        styles = {(ln.get_linestyle(), mcolors.to_hex(ln.get_color())) for ln in ax.lines}
        assert len(styles) == 1 and len(ax.lines) == 3
        looks.append(styles.pop())
    assert len({ls for ls, _ in looks}) == len({c for _, c in looks}) == n


def _grid_alphas(ax):
    lines = ax.get_xgridlines() + ax.get_ygridlines()
    assert lines and all(ln.get_visible() for ln in lines), "no grid"
    return {ln.get_alpha() for ln in lines}


def test_every_panel_of_the_three_figures_has_the_same_faint_grid(drawn, tmp_path):
    sols = {a: [_sol(a, h) for h in (4, 8)] for a in (22.0, 28.0)}
    figures.profile_figure(sols[22.0][0], tmp_path / "p.png")
    figures.figure1(sols, tmp_path / "f1.png")
    figures.figure2(sols, tmp_path / "f2.png")
    alphas = set()
    for fig in drawn:
        for ax in fig.axes:
            alphas |= _grid_alphas(ax)
    assert len(drawn) == 3 and len(alphas) == 1 and 0 < alphas.pop() < 1
