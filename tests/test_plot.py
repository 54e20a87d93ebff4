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


def _result(S=4, N=6, K=3, C=3, T=16):
    """A synthetic RunResult: particle 2 of sample 1 moves on the ellipse
    r̃ = R + a sin θ + b cos θ; σ = γ0 (G' sin θ + G'' cos θ)."""
    from jamshear.result import RunResult

    z = np.zeros
    theta = 2 * np.pi * np.arange(T) / T
    R = rng.uniform(0, 5, (S, N, 2))
    a = z((S, K, N, 2))
    b = z((S, K, N, 2))
    a[1, 0, 2] = [0.3, 0.0]
    b[1, 0, 2] = [0.0, 0.1]
    traj = (R[:, None] + np.sin(theta)[None, :, None, None] * a[:, None, 0]
            + (np.cos(theta)[None, :, None, None] - 1) * b[:, None, 0])
    g0 = np.array([1e-3, 1e-3, 1e-2, 1e-2])
    Gp, Gpp = np.array([0.1, 0.11, 0.05, 0.06]), np.array([0.02, 0.02, 0.03, 0.03])
    Gn_c = np.repeat(np.stack([Gp, z(S), z(S)], -1)[:, None], C, 1)
    Gppn_c = np.repeat(np.stack([Gpp, z(S), z(S)], -1)[:, None], C, 1)
    return RunResult.from_data({
        "G_storage": Gp, "G_loss": Gpp, "G_storage_n": Gn_c[:, -1], "G_loss_n": Gppn_c[:, -1],
        "G_storage_cycle": Gn_c[..., 0], "G_loss_cycle": Gppn_c[..., 0],
        "strobe_positions": np.repeat(R[:, None], C + 1, 1), "fourier/R": R, "fourier/a": a,
        "fourier/b": b, "N_cc": z(S, int), "diameters": np.ones((S, N)),
        "box_size": np.full(S, 5.0), "phi": np.full(S, 0.87), "gamma0": g0,
        "dr": np.array([[1e-3, 1e-6, 1e-7]] * S), "absorbing": np.array([1, 1, 0, 0], bool),
        "trajectory/positions": traj, "trajectory/theta": theta,
        "trajectory/sigma": g0[:, None] * (Gp[:, None] * np.sin(theta) + Gpp[:, None]
                                           * np.cos(theta)),
    }, {"omega": 0.1, "record_cycles": 1, "d_c": 1e-4, "cycles": C})


def test_figures_from_a_run_result_draw_the_result():
    res = _result()
    fig = PL.moduli(res)
    # panel (a): two groups (γ0 = 1e-3, 1e-2); G' means are the group means
    ys = sorted(np.concatenate([ln.get_ydata() for ln in fig.axes[0].lines]))
    for m in (0.105, 0.055, 0.02, 0.03):
        assert np.isclose(ys, m).any(), m
    _check(fig, 2)
    fig = PL.trajectory(res, sample=1)  # default particle: largest |a^(1)| = particle 2
    x, y = fig.axes[0].lines[0].get_data()
    np.testing.assert_allclose([x.min(), x.max(), y.min(), y.max()],
                               [-0.3, 0.3, -0.2, 0.0], atol=1e-12)
    _check(fig)
    fig = PL.lissajous(res)
    x, y = fig.axes[0].lines[0].get_data()  # sample 0: σ/γ0 = G' sin θ + G'' cos θ
    np.testing.assert_allclose(x, np.sin(res.trajectory_theta))
    np.testing.assert_allclose(y, 0.1 * x + 0.02 * np.cos(res.trajectory_theta), atol=1e-14)
    _check(fig)
    _check(PL.dr(res))
    with pytest.raises(Exception, match="kind"):
        PL.draw(res, "nope")


def test_plot_command_writes_a_png(tmp_path, capsys):
    from jamshear.cli import main
    from jamshear.runfile import write_run

    write_run(tmp_path / "r.h5", _result())
    for kind in PL.KINDS:
        out = tmp_path / f"{kind}.png"
        assert main(["plot", str(tmp_path / "r.h5"), "--kind", kind, "--out", str(out)]) == 0
        assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["plot", str(tmp_path / "r.h5"), "--kind", "trajectory", "--sample", "9",
                 "--out", str(tmp_path / "x.png")]) == 2
    assert "--sample" in capsys.readouterr().err
