"""Moduli and harmonics from σ(θ) on a periodic grid: synthetic stresses with exact answers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear.analysis import moduli
from tolerances import ROUNDOFF_REL

ROUNDOFF = 1e-13


def synthetic(gamma0, gp, gpp, g3, m):
    th = 2 * np.pi * np.arange(m) / m
    return gamma0 * (gp * np.sin(th) + gpp * np.cos(th) + g3 * np.sin(3 * th))


@pytest.mark.parametrize("m", [16, 257, 1000])
def test_harmonics_recover_synthetic_inputs(m):
    g0, gp, gpp, g3 = 0.02, 0.071, 0.0213, -0.0042
    gs, gl = moduli.harmonics(synthetic(g0, gp, gpp, g3, m), g0, 5)
    np.testing.assert_allclose(gs, [gp, 0, g3, 0, 0], atol=ROUNDOFF)
    np.testing.assert_allclose(gl, [gpp, 0, 0, 0, 0], atol=ROUNDOFF)


def test_harmonics_match_continuous_integral():
    # σ = exp(sin θ) is not a trigonometric polynomial: compare with scipy quadrature
    from scipy.integrate import quad

    g0 = 0.5
    gs, gl = moduli.harmonics(np.exp(np.sin(2 * np.pi * np.arange(64) / 64)), g0, 3)
    for n in (1, 2, 3):
        ref_s = quad(lambda t: np.exp(np.sin(t)) * np.sin(n * t), 0, 2 * np.pi)[0]
        ref_c = quad(lambda t: np.exp(np.sin(t)) * np.cos(n * t), 0, 2 * np.pi)[0]
        assert abs(gs[n - 1] - ref_s / (np.pi * g0)) < 1e-12
        assert abs(gl[n - 1] - ref_c / (np.pi * g0)) < 1e-12


def test_from_sums_agrees_with_harmonics_batched():
    rng = np.random.default_rng(0)
    m, K = 128, 5
    sig = rng.normal(size=(3, 2, m))
    g0 = np.array([[0.01, 0.02]] * 3)
    th = 2 * np.pi * np.arange(m) / m
    n = np.arange(1, K + 1)[:, None] * th
    ss = np.einsum("...m,km->...k", sig, np.sin(n))  # the engine's running sums
    sc = np.einsum("...m,km->...k", sig, np.cos(n))
    a = moduli.harmonics_from_sums(ss, sc, g0, m)
    b = moduli.harmonics(sig, g0, K)
    for x, y in zip(a, b):
        assert x.shape == (3, 2, K)
        np.testing.assert_allclose(x, y, rtol=ROUNDOFF_REL, atol=1e-14)


def test_stress_from_harmonics_round_trip_and_ratio():
    rng = np.random.default_rng(1)
    gs, gl = rng.normal(size=(2, 5))
    th = moduli.phase_grid(64)
    sig = moduli.stress_from_harmonics(gs, gl, 0.03, th)
    back = moduli.harmonics(sig, 0.03, 5)
    np.testing.assert_allclose(back[0], gs, atol=1e-13)
    np.testing.assert_allclose(back[1], gl, atol=1e-13)
    ratio = moduli.higher_harmonic_ratio(gs, gl)
    expect = np.sqrt(np.sum(gs[1:] ** 2 + gl[1:] ** 2) / (gs[0] ** 2 + gl[0] ** 2))
    assert abs(ratio - expect) < 1e-13


def test_ensemble_mean_standard_error():
    x = np.array([[1.0, 2.0], [3.0, 5.0], [2.0, 2.0], [6.0, 1.0]])
    mean, se = moduli.ensemble_mean(x)
    np.testing.assert_allclose(mean, x.mean(0))
    np.testing.assert_allclose(se, x.std(0, ddof=1) / 2.0)
    m1, s1 = moduli.ensemble_mean(x[:1])
    np.testing.assert_allclose(m1, x[0])
    assert np.all(np.asarray(s1) == 0)


def test_jit_and_vmap():
    sig = jnp.asarray(np.random.default_rng(2).normal(size=(4, 100)))
    g0 = jnp.linspace(0.01, 0.04, 4)
    f = jax.jit(moduli.harmonics, static_argnums=2)
    v = jax.vmap(lambda s, g: moduli.harmonics(s, g, 3))(sig, g0)
    loop = [moduli.harmonics(sig[i], g0[i], 3) for i in range(4)]
    np.testing.assert_allclose(f(sig, g0, 3)[0], np.stack([l[0] for l in loop]), rtol=ROUNDOFF_REL)
    np.testing.assert_allclose(v[1], np.stack([l[1] for l in loop]), rtol=ROUNDOFF_REL)
