"""Linear response (docs/model.md §10) against the independent dense-Hessian reference, hand-written
forces, a direct complex solve, and physical facts (Kelvin–Voigt, bounds, invariance)."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import energy as E
from jamshear.analysis import linear as LR
from jamshear.cli import main
from jamshear.io import Packings, read_packings, write_packings
from jamshear.space import to_real
from tolerances import ROUNDOFF_ABS, ROUNDOFF_REL

# The reference is another float64 dense-Hessian code: the same formulae, so agreement is
# round-off (~1e-13 measured); the brief asks ≤ 1e-8 for G_aff and ≤ 1e-6 for the rest.
G_AFF_REL = 1e-8
REF_REL = 1e-6
# Two algorithms in float64 on a matrix of condition λ_max/λ_min ≈ 5e3: round-off.
ALG_REL = 1e-9
# Central finite differences (h = 1e-6) of a piecewise-quadratic energy: round-off only.
FD_ABS = 1e-7


@pytest.fixture(scope="module")
def lr(reference_packing):
    p = reference_packing
    return LR.linear_response(p["positions"], p["diameters"], p["L"])


def rel(a, b):
    return np.max(np.abs(np.asarray(a) - np.asarray(b)) / np.abs(np.asarray(b)))


def test_static_against_reference(lr, reference_packing):
    ref = reference_packing["ref"]["static"]
    assert rel(lr.modes.G_aff, ref["G_aff"]) <= G_AFF_REL
    assert rel(lr.G_static, ref["G_static"]) <= REF_REL
    assert rel(lr.lambda_min, ref["lambda_min_nonzero"]) <= REF_REL
    assert rel(lr.lambda_max, ref["lambda_max"]) <= REF_REL
    assert lr.n_rattlers == ref["n_rattlers_z_lt_3"]
    assert lr.n_contacts == ref["n_contacts"]
    assert lr.n_extra_zero_modes == 0
    assert lr.modes.eigenvalues.size == 2 * (256 - lr.n_rattlers) - 2
    assert lr.translation_residual < ROUNDOFF_ABS


@pytest.mark.parametrize("key,suffix", [("linear_response_steady", ""),
                                        ("linear_response_cycle3_from_rest", "_from_rest")])
def test_complex_modulus_against_reference(lr, reference_packing, key, suffix):
    ref = reference_packing["ref"][key]
    out = LR.summary(lr, ref["omega"], cycle=3)
    assert rel(out["G_storage" + suffix], ref["G_storage"]) <= REF_REL
    assert rel(out["G_loss" + suffix], ref["G_loss"]) <= REF_REL


def test_hessian_and_xi_match_finite_differences_of_forces(reference_packing):
    """H and Ξ by autodiff through r = B s at γ = 0.05 (B ≠ L·I, docs/model.md §12) against
    central differences of the hand-written lab-frame forces."""
    p, gamma = reference_packing, 0.05
    L, n = p["L"], len(p["diameters"])
    s = jnp.asarray(p["positions"] / L)
    pl, _, _, _ = LR.prepare_pairs(s, p["diameters"], L, gamma)
    r = to_real(s, L, gamma)
    H, Xi, d2g = jax.jit(LR.hessian_terms)(r, pl, L, gamma, 1.0)
    v = jnp.asarray(np.random.default_rng(1).normal(size=(n, 2)))
    h = 1e-6

    def force_at(rr, g):  # −∂U/∂r at real positions rr in the box B(g)
        from jamshear.space import to_fractional

        return E.forces(to_fractional(rr, L, g), pl, L, g)

    fd_H = -(force_at(r + h * v, gamma) - force_at(r - h * v, gamma)) / (2 * h)
    assert np.max(np.abs(H @ v.reshape(-1) - fd_H.reshape(-1))) < FD_ABS
    # Ξ: affine shear at fixed fractional positions s
    fd_X = -(E.forces(s, pl, L, gamma + h) - E.forces(s, pl, L, gamma - h)) / (2 * h)
    assert np.max(np.abs(Xi - fd_X.reshape(-1))) < FD_ABS
    assert rel(d2g / L**2, E.born_modulus(s, pl, L, gamma)) < ROUNDOFF_REL


def test_eigen_sums_equal_direct_solves(lr, reference_packing):
    """Mode sums vs a linear solve of the reduced problem and a complex solve of
    (K + iωζ) ξ; and vs numpy's pseudo-inverse of the full 2N Hessian."""
    p = reference_packing
    L = p["L"]
    s = jnp.asarray(p["positions"] / L)
    pl, _, ratt, keep = LR.prepare_pairs(s, p["diameters"], L)
    args = (s, jnp.asarray(p["diameters"]), pl, L, jnp.asarray(ratt), jnp.asarray(keep), 0.0, 1.0)
    assert rel(jax.jit(LR.static_modulus)(*args), lr.G_static) < ALG_REL
    K, xi, d2g, _ = jax.jit(LR._reduced)(*args)
    K, xi = np.asarray(K), np.asarray(xi)
    for w, zeta in [(1e-2, 1.0), (3e-3, 2.5)]:
        g = d2g / L**2 - xi @ np.linalg.solve(K + 1j * w * zeta * np.eye(len(xi)), xi) / L**2
        gs, gl = LR.complex_modulus(lr.modes, jnp.array([w]), zeta)
        assert rel(gs, g.real) < ALG_REL and rel(gl, g.imag) < ALG_REL
    H, Xi, _ = jax.jit(LR.hessian_terms)(to_real(s, L, 0.0), LR.masked_pairs(
        pl, jnp.asarray(p["diameters"]), jnp.asarray(ratt)), L, 0.0, 1.0)
    g_pinv = (d2g - Xi @ np.linalg.pinv(np.asarray(H), rcond=1e-10, hermitian=True) @ Xi) / L**2
    assert rel(g_pinv, lr.G_static) < ALG_REL


def test_kelvin_voigt_and_bounds(lr):
    """G'' ∝ ω for ω ≪ λ_min/ζ (slope 1 on log-log, coefficient Σ c²ζ/λ²/L²);
    G_static ≤ G'(ω) ≤ G_aff, G' increasing in ω, G' → G_aff as ω → ∞."""
    m = lr.modes
    w = jnp.logspace(-8, -6, 5)
    _, gl = LR.complex_modulus(m, w)
    slope = np.polyfit(np.log(w), np.log(np.asarray(gl)), 1)[0]
    assert abs(slope - 1) < 1e-6
    eta = float(jnp.sum(m.coupling**2 / m.eigenvalues**2) / m.L**2)
    assert rel(gl / w, eta) < 1e-4  # next term is O((ω/λ_min)²) ≈ 1e-6 relative
    wide = jnp.logspace(-6, 3, 40)
    gs, gl = (np.asarray(a) for a in LR.complex_modulus(m, wide))
    assert np.all(gs >= lr.G_static * (1 - 1e-12)) and np.all(gs <= float(m.G_aff))
    assert np.all(np.diff(gs) > 0) and np.all(gl > 0)
    assert rel(LR.complex_modulus(m, jnp.array([1e9]))[0], m.G_aff) < 1e-8


def test_from_rest_approaches_steady_state(lr):
    w = jnp.array([1e-2])
    steady = LR.complex_modulus(lr.modes, w)
    late = LR.complex_modulus_from_rest(lr.modes, w, cycle=200)
    early = LR.complex_modulus_from_rest(lr.modes, w, cycle=1)
    assert rel(late[0], steady[0]) < ROUNDOFF_REL and rel(late[1], steady[1]) < ROUNDOFF_REL
    assert rel(early[0], steady[0]) > 1e-4  # the start-up transient is visible


def test_cli_json_matches_function_and_translation_invariance(tmp_path, capsys, lr,
                                                             reference_packing):
    p = reference_packing
    L = p["L"]
    shifted = np.mod(p["positions"] + np.array([3.1, -7.7]), L)  # same packing, translated
    pos = np.stack([p["positions"], shifted])
    dia = np.stack([p["diameters"]] * 2)
    box = np.array([L, L])
    phi = np.sum(np.pi * dia**2 / 4, -1) / box**2
    path = tmp_path / "packings.h5"
    write_packings(path, Packings(pos, dia, box, phi), {}, {})
    omega = [1e-1, 1e-2, 1e-3]
    assert main(["linear", str(path), "--omega", *map(str, omega), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [o["sample"] for o in out] == [0, 1]
    want = LR.summary(lr, omega)
    for o in out:
        for key in ("G_aff", "G_static", "lambda_min", "lambda_max"):
            assert rel(o[key], want[key]) < 1e-9, key
        for key in ("G_storage", "G_loss", "G_storage_from_rest", "G_loss_from_rest"):
            assert rel(o[key], want[key]) < 1e-9, key
        assert o["omega"] == omega and o["n_rattlers"] == want["n_rattlers"]
    gs, gl = LR.complex_modulus_batch(read_packings(path)[0], omega)
    assert gs.shape == (2, 3) and rel(gs, [want["G_storage"]] * 2) < 1e-9
    assert rel(gl, [want["G_loss"]] * 2) < 1e-9
    assert main(["linear", str(path), "--samples", "1", "--omega", "1e-2"]) == 0
    table = capsys.readouterr().out
    assert "sample 1" in table and "sample 0" not in table and "G_static" in table


@pytest.mark.parametrize("argv,msg", [
    (["--omega", "0"], "--omega=0.0 is outside"),
    (["--samples", "5"], "--samples index 5 is outside"),
    (["--zeta", "-1"], "--zeta=-1.0 is outside"),
])
def test_cli_bad_input(tmp_path, capsys, reference_packing, argv, msg):
    p = reference_packing
    path = tmp_path / "one.h5"
    write_packings(path, Packings(p["positions"][None], p["diameters"][None],
                                  np.array([p["L"]]), np.array([0.87])), {}, {})
    assert main(["linear", str(path), *argv]) == 2
    assert msg in capsys.readouterr().err


def test_cli_missing_file(capsys, tmp_path):
    assert main(["linear", str(tmp_path / "none.h5")]) == 2
    assert "file not found" in capsys.readouterr().err
