"""The oscillatory-shear engine against independent codes and its own invariants."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import oscillatory as R
from jamshear.analysis import fourier as F
from jamshear.analysis import moduli as M
from jamshear.checks import ParameterError
from jamshear.io import Packings
from tolerances import FEW_OPS_REL, ROUNDOFF_REL


def _ref_packings(ref, copies=1):
    return Packings(
        np.repeat(ref["positions"][None], copies, 0),
        np.repeat(ref["diameters"][None], copies, 0),
        np.full(copies, ref["L"]),
        np.full(copies, 0.87),
    )


@pytest.fixture(scope="module")
def ref_run_5_cycles(reference_packing):
    pk = _ref_packings(reference_packing)
    cfg = R.make_config(0.01, 1e-2, samples=1, cycles=5, integrator="euler")  # refs: Euler
    return R.run(pk, cfg, progress=False)


def test_moduli_match_lammps_and_independent_euler(ref_run_5_cycles, reference_packing):
    """G'_n, G''_n (n = 1..5) at γ0 = 0.01, ω = 1e-2, 5 cycles.

    Tolerances: the independent docs/model.md §2 Euler code integrates the same scheme, so only
    summation order differs (≤ 1e-6 G'_1 absolute, measured ~1e-9); LAMMPS's
    deform/remap update differs at O(Δt²)-ish (≤ 1e-5 G'_1, measured ~3e-7)."""
    ref = reference_packing["ref"]["gamma0_0.01_omega_1e-2_5_cycles"]
    d = ref_run_5_cycles.data
    assert ref_run_5_cycles.attrs["steps_per_cycle"] == ref["n_step"]
    assert ref_run_5_cycles.attrs["dt_eff"] == pytest.approx(ref["dt_eff"], rel=FEW_OPS_REL)
    scale = ref["euler_fractional_SPEC_section2"]["G_storage_n"][0]
    for code, tol in [("euler_fractional_SPEC_section2", 1e-6),
                      ("LAMMPS_2025_fix_brownian_rng_none_deform_wiggle_remap_x", 1e-5)]:
        np.testing.assert_allclose(d["G_storage_n"][0], ref[code]["G_storage_n"], rtol=0,
                                   atol=tol * scale)
        np.testing.assert_allclose(d["G_loss_n"][0], ref[code]["G_loss_n"], rtol=0,
                                   atol=tol * scale)
    assert d["dr"][0, -1] == pytest.approx(
        ref["euler_fractional_SPEC_section2"]["dr_last_cycle"], rel=1e-4)
    assert d["absorbing"][0] and d["period"][0] == 1


def test_pair_split_sums_to_the_modulus(ref_run_5_cycles):
    """Per-pair first-harmonic stress of the last cycle adds up to G', G'' (spring stress
    is the whole overdamped stress), and pairs whose contact changed carry part of it."""
    d = ref_run_5_cycles.data
    np.testing.assert_allclose(d["pair_G_storage"].sum(-1), d["G_storage"], rtol=1e-11)
    np.testing.assert_allclose(d["pair_G_loss"].sum(-1), d["G_loss"], rtol=1e-11)
    changing = d["contact_toggles"] > 0
    assert changing.any()
    assert abs(np.sum(d["pair_G_storage"] * changing)) > 0


def test_analyze_reconstructed_loop_carries_the_modulus(ref_run_5_cycles, tmp_path):
    """`jamshear analyze` on a real run: the exact stress along the loop rebuilt from all K
    modes reproduces the simulated G', G'' (the loop is closed and smooth, so truncation
    at K = 5 costs little), and the split of the simulated G' adds up."""
    import h5py

    from jamshear.cli import main

    path = tmp_path / "run.h5"
    R.write_run(path, ref_run_5_cycles)
    assert main(["analyze", str(path)]) == 0
    with h5py.File(path) as f:
        g, gl = f["G_storage"][0], f["G_loss"][0]
    with h5py.File(tmp_path / "run.analysis.h5") as f:  # written next to the run file
        modes = list(f["reconstructed/n_modes"][()])
        rec = f["reconstructed/G_storage"][0]
        rec_loss = f["reconstructed/G_loss"][0]
        split = f["changing/G_storage"][0] + f["persistent/G_storage"][0]
    assert modes[-1] == 5
    assert abs(rec[-1] - g) / g < 0.02, (rec, g)
    assert abs(rec_loss[-1] - gl) / gl < 0.05, (rec_loss, gl)
    assert split == pytest.approx(g, rel=1e-10)


def test_schedule_identity(ref_run_5_cycles):
    a = ref_run_5_cycles.attrs
    assert a["dt_eff"] * a["steps_per_cycle"] * a["omega"] == pytest.approx(2 * math.pi, rel=FEW_OPS_REL)
    assert a["dt_eff"] <= a["dt"]


def test_output_shapes(ref_run_5_cycles):
    d = ref_run_5_cycles.data
    S, N, K, C = 1, 256, 5, 5
    assert d["G_storage"].shape == (S,) and d["G_storage_n"].shape == (S, K)
    assert d["G_storage_cycle"].shape == (S, C)
    assert d["strobe_positions"].shape == (S, C + 1, N, 2)
    assert d["dr"].shape == (S, C)
    assert d["fourier/R"].shape == (S, N, 2) and d["fourier/a"].shape == (S, K, N, 2)
    assert d["final_positions"].shape == (S, N, 2)
    L = d["box_size"][0]
    assert np.all((d["final_positions"] >= 0) & (d["final_positions"] < L))
    # last cycle of the per-cycle record is the reported value
    assert d["G_storage_cycle"][0, -1] == d["G_storage"][0]


def test_dynamics_matches_linear_response_from_rest(reference_packing):
    """γ0 = 1e-6, ω = 1e-2, 3 cycles from rest: the exact continuous-time linear response
    over cycle 3 (independent Hessian code). Euler's O(Δt) error: measured 1e-5 in G',
    1.6e-4 in G'' (the paper's Euler scheme is 2.6e-4 off); the issue allows 1e-3."""
    lr = reference_packing["ref"]["linear_response_cycle3_from_rest"]
    pk = _ref_packings(reference_packing)
    res = R.run(pk, R.make_config(1e-6, 1e-2, samples=1, cycles=3, record_cycles=0,
                                  integrator="euler"), progress=False)
    d = res.data
    assert d["G_storage"][0] == pytest.approx(lr["G_storage"][0], rel=1e-4)
    assert d["G_loss"][0] == pytest.approx(lr["G_loss"][0], rel=1e-3)


@pytest.fixture(scope="module")
def small_runs(reference_packing):
    """Two samples with different γ0 in one batch, and each alone (ω = 0.2; the Euler
    engine: RKC's batches are tests/test_rkc.py's)."""
    pk = _ref_packings(reference_packing, 2)
    kw = dict(cycles=2, record_phases=32, chunk_steps=100, integrator="euler")
    both = R.run(pk, R.make_config([2e-3, 2e-2], 0.2, samples=2, **kw), progress=False)
    one = [R.run(pk.select([b]), R.make_config(g, 0.2, samples=1, **kw), progress=False)
           for b, g in enumerate([2e-3, 2e-2])]
    return both, one


def test_batch_equals_one_by_one(small_runs):
    both, one = small_runs
    for key in ["G_storage_n", "G_loss_n", "fourier/a", "fourier/b", "fourier/R",
                "strobe_positions", "N_cc"]:
        joined = np.concatenate([o.data[key] for o in one])
        np.testing.assert_allclose(both.data[key], joined, rtol=1e-11, atol=1e-14,
                                   err_msg=key)


def test_accumulators_equal_posthoc_integrals(reference_packing):
    """Record every step of the last cycle, then integrate σ(θ) and r̃(θ) after the
    fact: the streamed harmonics and Fourier coefficients must agree to round-off."""
    pk = _ref_packings(reference_packing)
    cfg = R.make_config(0.02, 0.5, samples=1, cycles=2, record_cycles=1,
                        record_phases=R.oscillation(0.5, 0.05, 2).steps_per_cycle,
                        integrator="euler")  # every Euler step recorded
    d = R.run(pk, cfg, progress=False).data
    n = d["trajectory/sigma"].shape[1]
    assert n == R.oscillation(0.5, 0.05, 2).steps_per_cycle
    np.testing.assert_allclose(np.diff(d["trajectory/theta"]), 2 * np.pi / n, rtol=ROUNDOFF_REL)
    Gn, Gppn = M.harmonics(d["trajectory/sigma"], 0.02, 5)
    np.testing.assert_allclose(d["G_storage_n"], Gn, rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(d["G_loss_n"], Gppn, rtol=1e-10, atol=1e-13)
    Rc, a, b = F.coefficients(d["trajectory/positions"], 5)
    L = d["box_size"][0]
    np.testing.assert_allclose(d["fourier/a"], a, atol=1e-12)
    np.testing.assert_allclose(d["fourier/b"], b, atol=1e-12)
    np.testing.assert_allclose(d["fourier/R"], np.mod(Rc, L), atol=1e-10)


def test_absorbing_small_and_plastic_large_amplitude(reference_packing):
    pk = _ref_packings(reference_packing, 2)
    d = R.run(pk, R.make_config([1e-3, 0.3], 0.1, samples=2, cycles=4, record_cycles=0,
                                integrator="euler"),  # at ω = 0.1 Euler is the cheaper
              progress=False).data
    assert bool(d["absorbing"][0]) and d["dr"][0, -1] < 1e-4
    assert not bool(d["absorbing"][1]) and d["dr"][1, -1] > 1e-3


def test_overflow_reallocates_instead_of_dropping(reference_packing, small_runs):
    """Starting with a far too small capacity gives the same physics as the default, and
    the same records: the start's list is grown before phase 0 is recorded (it was not:
    phase 0's σ and the start's energy came from a truncated list)."""
    pk = _ref_packings(reference_packing, 2).select([0])
    kw = dict(cycles=2, record_phases=32, chunk_steps=100, integrator="euler")
    tiny = R.run(pk, R.make_config(2e-3, 0.2, samples=1, **kw), progress=False, capacity=256)
    ref = small_runs[1][0]
    assert tiny.attrs["pair_capacity"] > 256
    for key in ("G_storage_n", "G_loss_n", "trajectory/positions", "trajectory/sigma",
                "trajectory/z_mean", "strobe_positions", "energy/potential"):
        np.testing.assert_allclose(tiny.data[key], ref.data[key], rtol=1e-10, atol=1e-13,
                                   err_msg=key)


def test_an_overflow_in_the_pipeline_drops_what_was_dispatched(reference_packing, small_runs,
                                                              monkeypatch):
    """The driver dispatches a chunk's successor and its recorded phase's values from the
    chunk's outputs before it reads the chunk's flags. A chunk that reports an overflow in
    the middle of a recorded cycle has both dropped: it is redone with a larger list, its
    successor is dispatched again from the redone outputs, and the run equals the default
    one, records included."""
    real, calls = R._make_chunk, []

    def make(*a, **k):
        chunk = real(*a, **k)

        def flagged(state, acc, system, nsteps):
            calls.append(nsteps)
            out = chunk(state, acc, system, nsteps)
            if len(calls) == 5:  # the 5th chunk of cycle 1 reports a (false) overflow
                out = (*out[:3], jnp.asarray(True))
            return out
        return flagged

    monkeypatch.setattr(R, "_make_chunk", make)
    pk = _ref_packings(reference_packing, 2).select([0])
    kw = dict(cycles=2, record_phases=32, chunk_steps=100, integrator="euler")
    run = R.run(pk, R.make_config(2e-3, 0.2, samples=1, **kw), progress=False)
    ref = small_runs[1][0]
    assert run.attrs["pair_capacity"] > ref.attrs["pair_capacity"]  # the redo's list
    # call 6 ran ahead from call 5's outputs and was dropped; calls 7 and 8 redo both spans
    assert calls[6] == calls[4] and calls[7] == calls[5]
    for key in ("G_storage_n", "G_loss_n", "trajectory/positions", "trajectory/sigma",
                "trajectory/z_mean", "strobe_positions", "N_cc"):
        np.testing.assert_allclose(run.data[key], ref.data[key], rtol=1e-10, atol=1e-13,
                                   err_msg=key)


def test_energy_balance_closes_at_order_dt(reference_packing):
    """W = D + ΔU over a cycle; the explicit Euler bookkeeping is first order in Δt."""
    pk = _ref_packings(reference_packing)
    errs = []
    for dt in (0.05, 0.025):
        d = R.run(pk, R.make_config(0.01, 0.2, samples=1, dt=dt, cycles=2, record_cycles=0,
                                    integrator="euler"), progress=False).data
        W, D = d["energy/work"][0, -1], d["energy/dissipated"][0, -1]
        dU = np.diff(d["energy/potential"][0])[-1]
        errs.append(abs(W - D - dU) / D)
    order = math.log(errs[0] / errs[1], 2)
    assert errs[0] < 0.02
    assert 0.8 < order < 1.3, (errs, order)


def test_blow_up_is_reported(reference_packing):
    """Two disks on top of each other (r = 0) make the force NaN; the in-loop status flag
    stops the run with a message instead of writing NaN results. (Harmonic contacts
    bound |F|, so a too-large Δt alone scrambles but cannot overflow the state.)"""
    pk = _ref_packings(reference_packing)
    pk.positions[0, 1] = pk.positions[0, 0]
    cfg = R.make_config(0.01, 0.2, samples=1, cycles=2, record_cycles=0, integrator="euler")
    with pytest.raises(R.RunFault, match="non-finite"):
        R.run(pk, cfg, progress=False, check_dt=False)


@pytest.mark.parametrize("kwargs, name", [
    (dict(gamma0=-0.1, omega=1e-2), "gamma0"),
    (dict(gamma0=0.6, omega=1e-2), "gamma0"),
    (dict(gamma0=0.01, omega=0.0), "omega"),
    (dict(gamma0=0.01, omega=-1.0), "omega"),
    (dict(gamma0=0.01, omega=1e-2, dt=0.0), "dt"),
    (dict(gamma0=0.01, omega=1e-2, cycles=0), "cycles"),
    (dict(gamma0=0.01, omega=1e-2, K=0), "K"),
    (dict(gamma0=0.01, omega=1e-2, dynamics="brownian"), "dynamics"),
])
def test_bad_parameters(kwargs, name):
    with pytest.raises(ParameterError, match=name):
        R.make_config(samples=1, **kwargs)


def test_dt_beyond_stability_limit_refused(reference_packing):
    pk = _ref_packings(reference_packing)
    with pytest.raises(ParameterError, match=r"dt=0\.4 .*stability"):
        R.run(pk, R.make_config(0.01, 1e-2, samples=1, dt=0.4, cycles=1, integrator="euler"),
              progress=False)  # the Δt check is Euler's


def test_max_eigenvalue_against_the_dense_hessian(reference_packing):
    """The power iteration behind the Δt check (jitted) against numpy's eigenvalues of the
    dense Hessian of the reference packing (analysis.linear.hessian_terms): a Rayleigh
    quotient never exceeds λ_max, and here 200 iterations converge to it (6e-9)."""
    import jax.numpy as jnp

    from jamshear import pairs as P
    from jamshear.analysis import linear as LIN
    from jamshear.dynamics.overdamped import max_eigenvalue

    r = jnp.asarray(reference_packing["positions"])
    d = jnp.asarray(reference_packing["diameters"])
    L = float(reference_packing["L"])
    pl = P.build(r / L, d, L, 0.0, float(d.max()) + 0.3, 2048)
    lam = np.linalg.eigvalsh(np.asarray(LIN.hessian_terms(r, pl, L)[0]))
    lam_max = float(np.max(np.abs(lam)))
    est = float(max_eigenvalue(r / L, pl, L, 1.0))
    assert lam_max > 0 and est <= lam_max * (1 + 1e-10)
    assert est >= (1 - 1e-6) * lam_max
    # k scales the spectrum
    np.testing.assert_allclose(float(max_eigenvalue(r / L, pl, L, 2.5)), 2.5 * est, rtol=1e-10)
