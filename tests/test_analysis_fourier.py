"""Fourier coefficients of trajectories: chosen coefficients come back, reconstruction."""

import jax
import numpy as np

from jamshear.analysis import fourier, moduli
from tolerances import ROUNDOFF_REL


def make(rng, S=2, N=7, K=4, M=64):
    R = rng.normal(size=(S, N, 2)) * 5
    a = rng.normal(size=(S, K, N, 2)) * 1e-2
    b = rng.normal(size=(S, K, N, 2)) * 1e-2
    th = 2 * np.pi * np.arange(M) / M
    n = np.arange(1, K + 1)
    sin, cos = np.sin(n[:, None] * th), np.cos(n[:, None] * th)  # (K, M)
    traj = R[:, None] + np.einsum("km,sknd->smnd", sin, a) + np.einsum("km,sknd->smnd", cos, b)
    return R, a, b, th, traj


def test_chosen_coefficients_come_back():
    R, a, b, th, traj = make(np.random.default_rng(0))
    R2, a2, b2 = fourier.coefficients(traj, 6)
    np.testing.assert_allclose(R2, R, atol=1e-13)
    np.testing.assert_allclose(a2[:, :4], a, atol=1e-13)
    np.testing.assert_allclose(b2[:, :4], b, atol=1e-13)
    np.testing.assert_allclose(a2[:, 4:], 0, atol=1e-13)
    np.testing.assert_allclose(b2[:, 4:], 0, atol=1e-13)


def test_from_sums_matches_coefficients():
    R, a, b, th, traj = make(np.random.default_rng(1))
    m = traj.shape[1]
    n = np.arange(1, 4)[:, None] * th
    sums = (traj.sum(1), np.einsum("km,smnd->sknd", np.sin(n), traj),
            np.einsum("km,smnd->sknd", np.cos(n), traj))
    for x, y in zip(fourier.coefficients_from_sums(*sums, m), fourier.coefficients(traj, 3)):
        np.testing.assert_allclose(x, y, rtol=ROUNDOFF_REL, atol=1e-13)


def test_reconstruct_reproduces_and_truncates():
    R, a, b, th, traj = make(np.random.default_rng(2))
    full = fourier.reconstruct(R, a, b, th, 4)
    np.testing.assert_allclose(full, traj, atol=1e-13)
    # first mode only: a straight line / ellipse R + a1 sin + b1 cos (supplement Fig. S15)
    one = fourier.reconstruct(R, a, b, th, 1)
    expect = R[:, None] + a[:, None, 0] * np.sin(th)[None, :, None, None] + b[:, None, 0] * np.cos(
        th)[None, :, None, None]
    np.testing.assert_allclose(one, expect, atol=1e-13)
    # traced n_modes (jit) gives the same truncation
    f = jax.jit(fourier.reconstruct)
    np.testing.assert_allclose(f(R, a, b, th, 2), fourier.reconstruct(R, a, b, th, 2), atol=1e-14)


def test_magnitudes():
    a = np.zeros((2, 3, 4, 2))
    a[0, 0, :, 0] = 3.0
    a[1, 0, :, 1] = 1.0
    a[:, 2] = [3.0, 4.0]
    np.testing.assert_allclose(fourier.magnitudes(a), [2.0, 0.0, 5.0])
    np.testing.assert_allclose(fourier.magnitudes(a[0]), [3.0, 0.0, 5.0])


def test_grid_is_shared_with_moduli():
    np.testing.assert_allclose(moduli.phase_grid(8), 2 * np.pi * np.arange(8) / 8)
