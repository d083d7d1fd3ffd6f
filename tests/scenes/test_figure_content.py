"""What the figures show (figures.py), read back from the matplotlib objects before they are saved.

A figure is a result too: the curves must be the solutions' own numbers, unconverged solutions
must be left out, and every figure must be closed after saving (a sweep or the figures command
draws hundreds of them). The solutions here are stand-ins with known profiles, so every expected
number is an input of the test.
"""
from __future__ import annotations

from types import SimpleNamespace

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from kinetic_bvp.scenes.incline import figures  # noqa: E402
from kinetic_bvp.physics import reference as ref  # noqa: E402


def _sol(angle, hold, converged=True, n=30):
    """A converged-looking solution of n nodes (a stand-in: the figures read only these fields)."""
    y = np.linspace(0, hold / 0.55, n)
    H = float(y[-1])
    return SimpleNamespace(
        converged=converged, H=H, U=0.1 * H * (1 + angle / 100), inclination_deg=angle, holdup=hold,
        profiles={"y_over_d": y, "u": y ** 1.5 * 0.01 * angle, "nu": 0.58 - 0.1 * (y / H) ** 4,
                  "T": 1e-3 * (1 + y / H), "L_over_d": 1 + 2 * (1 - y / H)})


@pytest.fixture
def saved(monkeypatch):
    """Figures handed to io.atomic_savefig, with the path and options; none may stay open."""
    got = []

    def fake(fig, path, **kw):
        got.append((fig, str(path), kw))
    monkeypatch.setattr(figures.io, "atomic_savefig", fake)
    before = set(plt.get_fignums())
    yield got
    assert set(plt.get_fignums()) == before, "a figure was left open"


def _xy(line):
    return np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)


def test_profile_figure_shows_the_four_profiles(saved, tmp_path):
    s = _sol(25.0, 6.0)
    figures.profile_figure(s, tmp_path / "p.png")
    (fig, path, kw), = saved
    assert path.endswith("p.png")
    axes = fig.axes
    assert len(axes) == 4
    for ax, key in zip(axes, ("u", "nu", "T", "L_over_d")):
        (line,) = ax.lines
        x, y = _xy(line)
        assert np.array_equal(x, s.profiles[key]) and np.array_equal(y, s.profiles["y_over_d"])
        assert ax.get_xlabel()
    assert axes[0].get_ylabel() == "y/d"
    title = fig._suptitle.get_text()
    assert "25 deg" in title and "hold-up 6 d" in title and f"{s.H:.4g}" in title and f"{s.U:.4g}" in title


def test_an_unconverged_solution_is_never_plotted(saved, tmp_path):
    with pytest.raises(ValueError, match="unconverged"):
        figures.profile_figure(_sol(25.0, 6.0, converged=False), tmp_path / "p.png")
    assert saved == []


def test_figure1_plots_each_angle_s_converged_solutions_and_the_flow_rule(saved, tmp_path):
    sols = {22.0: [_sol(22.0, h) for h in (8, 3, 5)] + [_sol(22.0, 20, converged=False)],
            28.0: [_sol(28.0, h) for h in (4, 10)], 25.0: [_sol(25.0, 5, converged=False)]}
    assert figures.figure1(sols, tmp_path / "f1.png") == tmp_path / "f1.png"
    (fig, _, _), = saved
    (ax,) = fig.axes
    lines = {ln.get_label(): ln for ln in ax.lines}
    assert not any("25" in k for k in lines), "an angle with no converged solution has no curve"
    for angle in (22.0, 28.0):
        ok = sorted((s for s in sols[angle] if s.converged), key=lambda s: s.H)
        x, y = _xy(lines[f"model, {angle:g}$^\\circ$"])
        assert np.array_equal(x, [s.H for s in ok]) and np.array_equal(y, [s.U for s in ok])
        xd, yd = _xy(lines[f"Pouliquen flow rule, {angle:g}$^\\circ$"])
        assert xd[0] == 1.0 and xd[-1] == pytest.approx(ok[-1].H)     # spans the model's depths
        # NaN where the flow rule gives no flow (below h_stop: about 18 d at 22 deg)
        assert np.allclose(yd, ref.pouliquen_velocity(xd, angle), rtol=1e-12, equal_nan=True)
    assert ax.get_xlabel() == "H/d" and ax.get_legend() is not None


@pytest.mark.parametrize("n", [2, 7])
def test_figure2_shows_profiles_from_thinnest_to_thickest(saved, tmp_path, n):
    holds = list(range(3, 3 + n))
    sols = {25.0: [_sol(25.0, h) for h in holds] + [_sol(25.0, 40, converged=False)],
            28.0: [_sol(28.0, 6.0)]}
    figures.figure2(sols, tmp_path / "f2.png", per_angle=4)
    (fig, _, _), = saved
    ax25, ax28 = fig.axes[:2]
    assert ax25.get_title().startswith("25") and ax28.get_title().startswith("28")
    shown = []
    for line in ax25.lines:
        x, y = _xy(line)
        match = [s for s in sols[25.0] if np.array_equal(y, s.profiles["y_over_d"])]
        assert len(match) == 1 and match[0].converged
        assert np.array_equal(x, match[0].profiles["nu"])
        shown.append(match[0].H)
    ok = sorted(s.H for s in sols[25.0] if s.converged)
    assert len(shown) == min(4, n) and min(shown) == ok[0] and max(shown) == ok[-1]
    notes = [(t.get_text(), t.xy) for t in ax25.texts]
    for H in shown:                                   # each profile is labelled at its top
        s = next(s for s in sols[25.0] if s.H == H)
        assert (f"H/d={H:.3g}", (s.profiles["nu"][-1], H)) in [(a, tuple(b)) for a, b in notes]
    assert fig.axes[0].get_ylabel() == "y/d"


def test_overview_draws_every_converged_case_of_a_file_in_order(saved, tmp_path):
    sols = [_sol(25.0, 8.0), _sol(25.0, 2.0), _sol(25.0, 5.0, converged=False)]
    figures.overview_figure(sols, tmp_path / "o.png", title="fig1_25deg")
    (fig, path, kw), = saved
    assert path.endswith("o.png")
    assert [ax.get_xlabel() for ax in fig.axes] == [r"$u/(gd)^{1/2}$", r"$\nu$", r"$T/(gd)$"]
    for ax, key in zip(fig.axes, ("u", "nu", "T")):
        assert len(ax.lines) == 2                               # the unconverged case is left out
        for line, s in zip(ax.lines, (sols[1], sols[0])):       # ordered by hold-up
            x, y = _xy(line)
            assert np.array_equal(x, s.profiles[key]) and np.array_equal(y, s.profiles["y_over_d"])
    assert [t.get_text() for t in fig.axes[0].get_legend().get_texts()] == ["25 deg, hold-up 2", "25 deg, hold-up 8"]
    assert fig._suptitle.get_text() == "fig1_25deg: 2 converged case(s)"
    with pytest.raises(ValueError, match="without a converged solution"):
        figures.overview_figure([sols[2]], tmp_path / "none.png")


def test_an_angle_outside_the_paper_has_one_colour_for_its_line_and_symbols(saved, tmp_path):
    # a user's 30 deg case: before, the model line and the flow-rule symbols took two colours
    figures.figure1({30.0: [_sol(30.0, h) for h in (4, 8)], 31.0: [_sol(31.0, 6)]}, tmp_path / "f.png")
    (fig, _, _), = saved
    lines = {ln.get_label(): ln for ln in fig.axes[0].lines}
    for a in ("30", "31"):
        assert lines[f"model, {a}$^\\circ$"].get_color() == lines[f"Pouliquen flow rule, {a}$^\\circ$"].get_color()
    assert lines["model, 30$^\\circ$"].get_color() != lines["model, 31$^\\circ$"].get_color()
