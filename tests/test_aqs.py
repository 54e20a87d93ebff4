"""AQS oscillatory shear (jamshear.aqs) against linear response and physical facts.

Independent references: the static modulus G = 0.05113785 and G_aff of the reference
packing (tests/data/reference, computed outside jamshear); the exact small-step energy
budget D = ½ L² (G_aff − G) Σ Δγ² of a reversible loop; forces recomputed from stored
positions on a freshly built pair list.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import aqs
from jamshear import energy as E
from jamshear import pairs as P
from jamshear.checks import ParameterError
from jamshear.io import Packings
from tolerances import ROUNDOFF_ABS, ROUNDOFF_REL

FTOL = 1e-12


def _packings(ref, S):
    pos, dia, L = ref["positions"], ref["diameters"], ref["L"]
    phi = np.sum(np.pi * dia**2 / 4) / L**2
    return Packings(np.repeat(pos[None], S, 0), np.repeat(dia[None], S, 0),
                    np.full(S, L), np.full(S, phi))


@pytest.fixture(scope="module")
def small(reference_packing):
    """γ0 = 1e-5 and 1e-4, M = 16, one cycle (reversible: no contact change)."""
    res = aqs.run_aqs(_packings(reference_packing, 2), [1e-5, 1e-4], 1, steps_per_cycle=16,
                      ftol=FTOL)
    return reference_packing, res


def test_small_strain_matches_static_modulus(small):
    ref, res = small
    G = ref["ref"]["static"]["G_static"]
    d = res.data
    # measured: |G'/G − 1| ≈ 1.5e-7 (γ0 = 1e-5), 7e-6 (γ0 = 1e-4; the first contact
    # nonlinearity); required by the issue: 1 %
    np.testing.assert_allclose(d["G_storage"], G, rtol=1e-4)
    assert np.all(d["N_cc"] == 0) and np.all(d["absorbing"])
    # higher harmonics vanish in the linear regime
    assert np.all(np.abs(d["G_storage_n"][:, 1:]) < 1e-4 * G)


def test_small_step_energy_budget(small):
    """A reversible loop dissipates only the discretisation energy of the affine steps,
    D_m = ½ L² (G_aff − G) Δγ_m² (to O(Δγ³)), while its σ(γ) loop has zero area."""
    ref, res = small
    st = ref["ref"]["static"]
    d = res.data
    gam = np.concatenate([d["aqs/gamma"], np.zeros((2, 1))], axis=1)
    pred = 0.5 * ref["L"] ** 2 * (st["G_aff"] - st["G_static"]) * np.sum(np.diff(gam) ** 2, 1)
    np.testing.assert_allclose(d["energy/dissipated"][:, 0], pred, rtol=1e-3)
    assert np.all(np.abs(d["aqs/dissipated"][:, 0]) < 1e-6 * pred)


def test_states_are_minima_and_sigma_path_consistent(small):
    """Stored strain-step states are minima at their γ (forces on a fresh list), their σ is
    the stored one, and the reversible σ(γ) is single valued: σ(θ) = σ(π − θ)."""
    ref, res = small
    d = res.data
    M = res.attrs["steps_per_cycle"]
    L = ref["L"]
    for b in range(2):
        for m in (3, 5, 12):
            s = jnp.asarray(d["trajectory/positions"][b, m] / L)
            g = float(d["aqs/gamma"][b, m])
            pl = P.build(s, jnp.asarray(ref["diameters"]), L, g, 1.01, 4096)
            fmax = float(jnp.max(jnp.abs(E.forces(s, pl, L, g))))
            assert fmax <= FTOL * (1 + 1e-6)
            np.testing.assert_allclose(float(E.shear_stress(s, pl, L, g)),
                                       d["aqs/sigma"][b, m], rtol=ROUNDOFF_REL)
        sig = d["aqs/sigma"][b]
        amp = np.ptp(sig)
        for m in range(1, M // 2):
            assert abs(sig[m] - sig[M // 2 - m]) < 1e-5 * amp


def test_batched_equals_single(small, reference_packing):
    """Batched = single run up to the minimisation tolerance (list rebuilds are batch-wide,
    so round-off differs; measured 4e-14 in σ ≈ 2e-4, bound ftol/λ_min · Ξ/L² ~ 1e-11)."""
    _, res = small
    one = aqs.run_aqs(_packings(reference_packing, 1), 1e-4, 1, steps_per_cycle=16, ftol=FTOL)
    np.testing.assert_allclose(one.data["aqs/sigma"][0], res.data["aqs/sigma"][1],
                               rtol=0, atol=ROUNDOFF_ABS)


def test_loss_modulus_vanishes_without_hysteresis(small):
    """G'' → 0 as γ0 → 0: γ0 = 1e-5, 1e-4 on the reference packing (the reversible loops of
    `small`). Measured |G''/G'| = 7e-7, 5e-8 (M = 16; ≲ 2e-7 at M = 64: minimisation noise
    ∝ ftol/γ0); the hysteretic loop of γ0 = 2e-2 (next test) has 6e-2."""
    _, res = small
    d = res.data
    assert np.all(np.abs(d["G_loss"]) < 1e-5 * d["G_storage"])


def test_loss_modulus_appears_with_hysteresis(reference_packing):
    """G'' > 0 with hysteretic (jumping) loops, and the loop area is the dissipation.

    Measured (M = 64, ftol = 1e-12, cycles 3 and 4 alike; the same with γ0 = 1e-4, 1e-5 in
    the batch): γ0 = 2e-2: G'' = 0.0031, G' = 0.0532, N_cc = 198, period-1 absorbing.
    (γ0 = 1e-2 at M = 64 settles into a *reversible* loop, G'' ≈ −2e-11 with N_cc = 37; at
    M = 128 into a hysteretic one, G'' = 0.0116: see the slow test.)
    """
    g0 = 2e-2
    res = aqs.run_aqs(_packings(reference_packing, 1), [g0], 3, steps_per_cycle=64, ftol=FTOL)
    d = res.data
    gs, gl = d["G_storage"][0], d["G_loss"][0]
    assert gl > 0.02 * gs and d["N_cc"][0] > 0
    # loop area (trapezoid over the polygon) = π γ0² G'' L² (spectral projection);
    # measured ratio 0.9984
    L = reference_packing["L"]
    np.testing.assert_allclose(d["aqs/dissipated"][0, -1], np.pi * g0**2 * gl * L**2,
                               rtol=2e-2)


@pytest.mark.slow
def test_loss_modulus_at_large_amplitudes(reference_packing):
    """γ0 = 0.01, 0.02 (M = 128, 4 cycles, ~3 min): G'' > 0 with contact changes.
    Measured: G'' = 0.0116 (N_cc = 127), 0.0027 (N_cc = 216); γ0 = 3e-3 has N_cc = 31 but
    reversible contact changes and G'' ≈ 1e-11."""
    res = aqs.run_aqs(_packings(reference_packing, 3), [3e-3, 1e-2, 2e-2], 4,
                      steps_per_cycle=128, ftol=FTOL)
    d = res.data
    assert np.all(d["N_cc"] > 0)
    assert abs(d["G_loss"][0]) < 1e-6 * d["G_storage"][0]
    assert np.all(d["G_loss"][1:] > 0.02 * d["G_storage"][1:])


def test_run_file_round_trip(small, tmp_path):
    from jamshear.io import open_h5
    from jamshear.oscillatory import write_run

    _, res = small
    path = tmp_path / "aqs.h5"
    write_run(path, res)
    with open_h5(path, kind="run") as f:
        assert f.attrs["protocol"] == "aqs"
        np.testing.assert_array_equal(f["G_storage"][()], res.data["G_storage"])
        assert f["aqs/sigma"].shape == (2, 16)


@pytest.mark.parametrize("kw", [dict(gamma0=0.0), dict(gamma0=0.7), dict(minimizer="bfgs"),
                                dict(steps_per_cycle=4), dict(ftol=-1.0)])
def test_parameter_errors(reference_packing, kw):
    args = dict(gamma0=1e-4, cycles=1, steps_per_cycle=16)
    args.update(kw)
    with pytest.raises(ParameterError):
        aqs.run_aqs(_packings(reference_packing, 1), **args)


def test_cli_protocol_aqs_writes_a_run_file(tmp_path, reference_packing):
    """`jamshear run --protocol aqs` writes the same run-file datasets as the dynamics."""
    import h5py

    from jamshear.cli import main
    from jamshear.io import Packings, write_packings

    pk = Packings(reference_packing["positions"][None], reference_packing["diameters"][None],
                  np.array([reference_packing["L"]]), np.array([0.87]))
    write_packings(tmp_path / "p.h5", pk, {}, {"N": 256})
    out = tmp_path / "aqs.h5"
    assert main(["run", str(tmp_path / "p.h5"), "--protocol", "aqs", "--gamma0", "1e-5",
                 "--cycles", "1", "--steps-per-cycle", "16", "--quiet", "--out", str(out)]) == 0
    with h5py.File(out) as f:
        assert f.attrs["protocol"] == "aqs"
        for key in ("G_storage", "G_loss", "G_storage_n", "strobe_positions", "fourier/a",
                    "absorbing", "aqs/sigma"):
            assert key in f, key
        g_static = reference_packing["ref"]["static"]["G_static"]
        assert f["G_storage"][0] == pytest.approx(g_static, rel=1e-2)
