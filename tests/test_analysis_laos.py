"""LAOS Chebyshev coefficients and Lissajous curves against hand-derived identities."""

import numpy as np

from jamshear.analysis import laos, moduli


def test_chebyshev_signs_and_viscous_scaling():
    gs = np.array([0.07, 0.01, -0.003, 0.02, 0.001])
    gl = np.array([0.02, 0.05, 0.004, 0.03, -0.002])
    c = laos.chebyshev(gs, gl, 1e-2)
    np.testing.assert_array_equal(c.n, [1, 3, 5])
    np.testing.assert_allclose(c.e, [0.07, 0.003, 0.001])  # e_n = G'_n (−1)^((n−1)/2)
    np.testing.assert_allclose(c.v, [2.0, 0.4, -0.2])  # v_n = G''_n / ω


def test_decomposition_is_exact_for_odd_harmonics():
    g0, w = 0.05, 1e-3
    gs = np.array([0.07, 0.0, -0.004, 0.0, 0.0015])
    gl = np.array([0.02, 0.0, 0.003, 0.0, -0.001])
    liss = laos.lissajous(gs, gl, g0, w, n_points=97)
    np.testing.assert_allclose(liss.sigma_elastic + liss.sigma_viscous, liss.sigma, atol=1e-15)
    # σ' is odd in γ and σ'' odd in γ̇; the full σ comes from the harmonics
    np.testing.assert_allclose(liss.sigma, moduli.stress_from_harmonics(gs, gl, g0, liss.theta))
    np.testing.assert_allclose(liss.gamma, g0 * np.sin(liss.theta))
    np.testing.assert_allclose(liss.gamma_dot, g0 * w * np.cos(liss.theta))
    # elastic stress is the average of σ over the two branches at the same γ (Ewoldt Eq. 5)
    th = liss.theta
    mirror = moduli.stress_from_harmonics(gs, gl, g0, np.pi - th)  # same γ, opposite γ̇
    np.testing.assert_allclose(0.5 * (liss.sigma + mirror), liss.sigma_elastic, atol=1e-15)


def test_measures_tangent_and_secant():
    g0, w = 0.05, 1e-3
    gs = np.array([0.07, 0.0, -0.004, 0.0, 0.0015])
    gl = np.array([0.02, 0.0, 0.003, 0.0, -0.001])
    m = laos.measures(laos.chebyshev(gs, gl, w))
    # G'_L = σ'(γ0)/γ0 and G'_M = dσ'/dγ at γ = 0, from the elastic curve itself
    x = np.array([0.0, 1e-6, 1.0])
    c = laos.chebyshev(gs, gl, w)
    sig_e = g0 * np.einsum("j,jt->t", c.e, laos.chebyshev_t(c.n, x))
    assert abs(m.G_L - sig_e[2] / g0) < 1e-14
    assert abs(m.G_M - (sig_e[1] - sig_e[0]) / (g0 * 1e-6)) < 1e-8
    np.testing.assert_allclose(m.G_M, gs[0] + 3 * gs[2] + 5 * gs[4])
    np.testing.assert_allclose(m.eta_L, (gl[0] + gl[2] + gl[4]) / w)
    np.testing.assert_allclose(m.S, (m.G_L - m.G_M) / m.G_L)
