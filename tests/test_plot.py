"""Every figure function of jamshear.plot draws from plain arrays (synthetic data)."""

import numpy as np
import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")

from jamshear import plot as PL  # noqa: E402

P, G, K = 3, 5, 5
g = np.logspace(-3, -1, G)
phis = [0.87, 0.86, 0.85]
rng = np.random.default_rng(0)
M = 0.1 - 0.02 * np.log10(g / 1e-3)[None] * np.ones((P, 1))
ab = (g[None] < 0.05) * np.ones((P, 1))
th = np.linspace(0, 2 * np.pi, 40, endpoint=False)
loop = np.stack([np.sin(th), 0.3 * np.sin(2 * th)], -1) * 1e-2


def _check(fig, n_axes_min=1):
    import matplotlib.pyplot as plt

    assert len(fig.axes) >= n_axes_min
    # at least one artist with data in the first axes, and it renders
    ax = fig.axes[0]
    assert ax.lines or ax.collections or ax.patches
    fig.canvas.draw()
    plt.close(fig)


def test_main_figures():
    _check(PL.fig1_trajectories(np.stack([loop, loop]), np.stack([loop, loop + 0.01])), 2)
    fig = PL.fig2_storage(g, M, 0.01 * M, 0.98 * M, ab, phis, 0.841,
                          np.array([[0.02, 0.04], [0.01, 0.02], [np.nan, np.nan]]))
    assert len(fig.axes[0].child_axes) == 1  # the scaling inset
    _check(fig)
    w = np.array([1e-2, 1e-3])
    _check(PL.fig3_loss(g, M / 2, M / 20, M / 2, phis, w, [0.02, 0.015], [1e-3, 1e-3],
                        np.logspace(-3, -2, 5), np.logspace(-3, -2, 5), aqs=0.01), 2)
    _check(PL.fig3_loss(g, M / 2, None, M / 2, phis, w, [0.02, 0.015], [1e-3, 1e-3], aqs=1e-12), 2)
    _check(PL.fig4_schematic(), 2)
    n = np.arange(1, K + 1)
    _check(PL.fig5_fourier(n, {"w=1e-2": (1e-2 / n, 5e-3 / n), "w=1e-3": (1e-2 / n, 4e-3 / n)},
                           g, 0.5 * g, 0.3 * g, 0.01 * g, 0.01 * g), 2)


def test_fig1_draws_the_given_points():
    """The plotted line is the input trajectory (no hidden transform)."""
    fig = PL.fig1_trajectories(np.stack([loop, loop]), np.stack([loop, 2 * loop]))
    line = fig.axes[1].lines[1]  # last cycle of panel (b): circles of 2*loop
    np.testing.assert_allclose(line.get_xdata(), 2 * loop[:, 0])
    np.testing.assert_allclose(line.get_ydata(), 2 * loop[:, 1])


def test_supplement_figures():
    cyc = np.arange(1, 11)
    _check(PL.moduli_vs_cycles(cyc, np.ones((2, 10)), None, np.ones((2, 10)), None, ["a", "b"]), 2)
    dr = np.exp(-cyc)[None] * np.ones((2, 1))
    dr[0, 0] = np.inf
    _check(PL.dr_vs_cycles(cyc, dr, ["a", "b"]))
    _check(PL.dr_vs_gamma0(g, 1e-6 * M, phis))
    _check(PL.stress_strain([[(0.02 * np.sin(th), np.sin(th + 0.2), "x")],
                             [(0.1 * np.sin(th), np.sin(th + 0.5), "y")]]), 2)
    _check(PL.trajectories_grid({"a": loop, "b": loop, "c": loop}), 3)
    _check(PL.loss_full(g, M, M / 10, ab, phis, np.array([[0.02, 0.04]] * P)))
    _check(PL.kelvin_voigt([1e-3, 1e-2], [0.1, 0.1], None, [1e-3, 1e-2], None,
                           np.logspace(-3, -2, 4), np.full(4, 0.1), np.logspace(-3, -2, 4),
                           rest=([1e-3, 1e-2], [0.1, 0.1], [1e-3, 1e-2])))
    _check(PL.reconstruction(loop, [loop] * 4), 4)
    _check(PL.ncc(g, 100 * g, 10 * g))
    _check(PL.theory_components(g, {"T1": g, "T2": -g}, {"T1''": g}), 2)
    _check(PL.harmonics(g, np.ones((3, G)), np.ones((3, G))), 2)
    _check(PL.underdamped(g, M[:2], M[:2], M[:2] / 2, M[:2] / 2, ab[:2], phis[:2], 0.841), 2)


def test_kelvin_voigt_slope_line_is_proportional_to_omega():
    w = np.array([1e-3, 1e-2, 1e-1])
    fig = PL.kelvin_voigt(w, [0.1] * 3, None, [2e-3, 1e-2, 0.2], None)
    dashed = [ln for ln in fig.axes[0].lines if ln.get_linestyle() == "--"][0]
    y = dashed.get_ydata()
    np.testing.assert_allclose(y / w, y[0] / w[0])
    np.testing.assert_allclose(y[0], 2e-3)  # through the lowest-ω point
