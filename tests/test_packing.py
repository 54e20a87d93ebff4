"""Packings by slow compression (docs/model.md §3): mechanical equilibrium, exact φ, determinism,
sane contact statistics; φ_J near the published 0.841 (slow)."""

import numpy as np
import pytest

from jamshear import packing
from jamshear.checks import ParameterError
from tolerances import EXACT_REL, FEW_OPS_REL

N, PHI = 64, 0.87


def numpy_forces(r, d, L, k=1.0):
    """All-pairs forces at γ = 0 (square box: per-component minimum image is exact)."""
    dr = r[:, None, :] - r[None, :, :]
    dr -= L * np.round(dr / L)
    dist = np.linalg.norm(dr, axis=-1)
    np.fill_diagonal(dist, np.inf)
    dij = 0.5 * (d[:, None] + d[None, :])
    mag = np.where(dist < dij, k * (dij - dist), 0.0) / dist
    return np.sum(mag[..., None] * dr, axis=1), np.sum(dist < dij) // 2, dij - dist


@pytest.fixture(scope="module")
def prepared():
    return packing.prepare(N, PHI, samples=2, seed=11)


def test_packing_is_in_mechanical_equilibrium(prepared):
    pk, st, phi_j = prepared
    assert phi_j is None
    assert pk.positions.shape == (2, N, 2) and pk.positions.dtype == np.float64
    for b in range(2):
        r, d, L = pk.positions[b], pk.diameters[b], pk.box_size[b]
        assert np.all((r >= 0) & (r < L))
        f, n_contacts, overlap = numpy_forces(r, d, L)
        assert np.max(np.abs(f)) <= 1e-12
        np.testing.assert_allclose(st.max_force[b], np.max(np.abs(f)), atol=1e-13)
        # every overlapping pair was seen (no lost pairs): contacts agree with brute force
        ratt = int(st.n_rattlers[b])
        assert n_contacts >= st.n_contacts[b]
        assert n_contacts <= st.n_contacts[b] + 2 * ratt  # rattler contacts are not counted
        e = 0.5 * np.sum(np.where(overlap > 0, overlap, 0.0) ** 2) / 2
        np.testing.assert_allclose(st.energy[b], e, rtol=1e-9)


def test_composition_and_exact_phi(prepared):
    pk, _, _ = prepared
    d = pk.diameters
    assert np.all(d[:, : N // 2] == 1.0) and np.allclose(d[:, N // 2:], 1 / 1.4, rtol=EXACT_REL)
    phi = np.sum(np.pi * d**2 / 4, axis=1) / pk.box_size**2
    np.testing.assert_allclose(phi, PHI, rtol=FEW_OPS_REL)
    np.testing.assert_allclose(pk.phi, PHI, rtol=FEW_OPS_REL)


def test_contact_statistics_are_sane(prepared):
    _, st, _ = prepared
    # above jamming: hyperstatic non-rattler network (z > 2d = 4), few rattlers,
    # positive pressure and energy; an isotropic packing has small |σ| compared to P
    assert np.all((st.z > 4.0) & (st.z < 6.0))
    assert np.all(st.n_rattlers < 0.1 * N)
    assert np.all(st.pressure > 0) and np.all(st.energy > 0)
    assert np.all(np.abs(st.sigma) < st.pressure)
    # isostaticity count: N_c ≥ 2 (N − N_r) − 1 non-rattler contacts (d = 2, periodic)
    assert np.all(st.n_contacts >= 2 * (N - st.n_rattlers) - 1)


def test_same_seed_same_arrays_other_seed_differs(prepared):
    pk, _, _ = prepared
    again, _, _ = packing.prepare(N, PHI, samples=2, seed=11)
    for a, b in zip(pk, again):
        np.testing.assert_array_equal(a, b)
    other, _, _ = packing.prepare(N, PHI, samples=2, seed=12)
    assert not np.allclose(other.positions, pk.positions)
    assert not np.allclose(pk.positions[0], pk.positions[1])  # samples differ too


def test_relax_reaches_tolerance_from_random_start():
    d = packing.bidisperse_diameters(32)[None]
    L = packing.box_side(d, 0.88)
    r = packing.random_positions(3, 1, 32, L)
    res = packing.relax(r, d, L, ftol=1e-12)
    f, _, _ = numpy_forces(res.positions[0], d[0], L[0])
    assert np.max(np.abs(f)) <= 1e-12 and res.max_force[0] <= 1e-12
    assert res.steps[0] > 0


def test_helpers():
    d = packing.bidisperse_diameters(6)
    np.testing.assert_allclose(d, [1, 1, 1, 1 / 1.4, 1 / 1.4, 1 / 1.4])
    L = packing.box_side(d, 0.5)
    np.testing.assert_allclose(packing.packing_fraction(d, L), 0.5, rtol=EXACT_REL)
    np.testing.assert_allclose(L**2, np.pi / 4 * (3 + 3 / 1.96) / 0.5, rtol=EXACT_REL)


@pytest.mark.parametrize("kw, name", [
    (dict(n=7, phi=0.87), "N"), (dict(n=0, phi=0.87), "N"), (dict(n=-4, phi=0.87), "N"),
    (dict(n=8, phi=0.0), "phi"), (dict(n=8, phi=1.0), "phi"), (dict(n=8, phi=1.3), "phi"),
    (dict(n=8, phi=0.87, samples=0), "samples"), (dict(n=8, phi=0.87, dphi=0.5), "dphi"),
])
def test_prepare_rejects_bad_input(kw, name):
    with pytest.raises(ParameterError, match=name):
        packing.prepare(**kw)


@pytest.mark.slow
def test_phi_j_near_published_value():
    """N = 256, four samples compressed to φ = 0.86, φ_J by decompression.

    Published: φ_J ≈ 0.841 (N = 1000). Sample-to-sample spread at N = 256 is ~0.003-0.005
    and finite-size φ_J is slightly lower; accept a mean within 0.006 of 0.841 and every
    sample within 0.015."""
    _, st, phi_j = packing.prepare(256, 0.86, samples=4, seed=2024, with_phi_j=True)
    print(f"phi_J per sample: {np.round(phi_j, 5)}; mean {phi_j.mean():.5f}, "
          f"std {phi_j.std(ddof=1):.5f}")
    assert abs(phi_j.mean() - 0.841) < 0.006
    assert np.all(np.abs(phi_j - 0.841) < 0.015)
    assert np.all(phi_j < 0.86)
