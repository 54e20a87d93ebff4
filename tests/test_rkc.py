"""The adaptive RKC2 integrator (jamshear.dynamics.rkc) against independent numbers:
the method's stability polynomial and order on y' = λy, the reference packing's Hessian
spectrum, the Δt → 0 limit of the Euler scheme (Richardson from Δt and Δt/2), the exact
linear response, the energy balance, and its own invariants (batch = one by one, resume
bit-identical)."""

import math
import os
import signal

import numpy as np
import pytest

from jamshear import oscillatory as R
from jamshear.checks import ParameterError
from jamshear.dynamics import rkc
from jamshear.io import Packings
from tolerances import FEW_OPS_REL


def _pk(ref, copies=1):
    return Packings(np.repeat(ref["positions"][None], copies, 0),
                    np.repeat(ref["diameters"][None], copies, 0),
                    np.full(copies, ref["L"]), np.full(copies, 0.87))


def _run(pk, g0, omega, integrator="rkc", **kw):
    kw.setdefault("record_cycles", 0)
    cfg = R.make_config(g0, omega, samples=pk.n_samples, integrator=integrator, **kw)
    return R.run(pk, cfg, progress=False)


def _sample(ref, gamma0):
    """The reference packing as one sample at ``gamma0`` for the stepper itself:
    ``(s0 (1, N, 2), System, ListParams)``."""
    import jax.numpy as jnp

    from jamshear.dynamics.overdamped import ListParams, System

    L = ref["L"]
    s0 = jnp.asarray(ref["positions"] / L)[None]
    sysm = System(jnp.array([L]), jnp.asarray(ref["diameters"])[None],
                  jnp.array([gamma0]), jnp.ones(1), jnp.ones(1))
    return s0, sysm, ListParams(1.0, 0.3, 1024)


def _unbatch(tree):
    """The one sample of a batch of one (scalars, such as ``step``, stay)."""
    import jax
    import jax.numpy as jnp

    return jax.tree.map(lambda a: a[0] if jnp.ndim(a) else a, tree)


# ------------------------------------------------------------------ the method itself


def _rkc_step_linear(z, s):
    """One RKC2 step of y' = λy, y0 = 1, h λ = z (the stability polynomial R_s(z))."""
    mu, nu, mut, gt, _ = rkc.coefficients(s)
    y = [1.0, 1.0 + mut[1] * z]
    for j in range(2, s + 1):
        y.append((1 - mu[j] - nu[j]) + mu[j] * y[-1] + nu[j] * y[-2] + mut[j] * z * y[-1]
                 + gt[j] * z)
    return y[-1]


@pytest.mark.parametrize("s", [2, 3, 10, 40, 160])
def test_stability_interval_covers_the_stage_rule(s):
    """|R_s(z)| ≤ 1 on [−β, 0] with β ≥ what s = 1 + ⌊√(1 + 1.54 hρ)⌋ allows
    (hρ < ((s−1)² − 1)/1.54), and R_s(z) = 1 + z + z²/2 + O(z³) (second order)."""
    zmax = max(((s - 1) ** 2 - 1) / 1.54, 1.9)
    z = -np.linspace(0, zmax, 20001)
    R_ = _rkc_step_linear(z, s)  # vectorised over z
    assert np.all(np.abs(R_) <= 1 + 1e-12)
    e1 = abs(_rkc_step_linear(-1e-2, s) - math.exp(-1e-2))
    e2 = abs(_rkc_step_linear(-2e-2, s) - math.exp(-2e-2))
    assert 6 < e2 / e1 < 10  # the z³ term: third-order local error


def test_stage_rule():
    assert int(rkc.stages_for(1e-3, 6.0)) == 2
    assert int(rkc.stages_for(314.0, 7.0)) == 1 + int(math.sqrt(1 + 1.54 * 314 * 7))


def test_fit_stages_takes_one_stage_fewer_only_where_cheaper_per_unit_time():
    """rkc.fit_stages over a range of proposed steps: never a longer step nor more
    stages; where it shortens, exactly one stage fewer at the longest step of that count
    (1e-6 longer needs the stage back), at no higher cost per unit time
    ((s + c)/h, c = rkc.STEP_COST), and stable on y' = −ρy (|R_s(−hρ)| ≤ 1 from the
    stage recursion itself, not the stage rule)."""
    import jax.numpy as jnp

    rho, c = 6.6, rkc.STEP_COST
    h = np.geomspace(0.05, 300.0, 4001)
    hf = np.asarray(rkc.fit_stages(jnp.asarray(h), rho))
    s = np.asarray(rkc.stages_for(jnp.asarray(h), rho))
    sf = np.asarray(rkc.stages_for(jnp.asarray(hf), rho))
    fit = hf < h
    assert 0.2 < fit.mean() < 0.8  # some of each
    assert np.all(hf <= h) and np.all(sf[fit] == s[fit] - 1) and np.all(sf[~fit] == s[~fit])
    assert np.all(np.asarray(rkc.stages_for(jnp.asarray(hf[fit] * (1 + 1e-6)), rho))
                  == s[fit])
    assert np.all((sf + c) / hf <= (s + c) / h * (1 + 1e-12))
    assert np.all(s[fit] > 2)  # two stages are the fewest
    # and the converse: a kept step (of more than two stages) would not have been
    # cheaper per unit time at the longest step of one stage fewer
    keep = ~fit & (s > 2)
    h_lo = ((s[keep] - 1) ** 2 - 1) / (1.54 * rho)
    assert np.all((s[keep] - 1 + c) / h_lo > (s[keep] + c) / h[keep])
    for k in np.flatnonzero(fit)[::50]:
        assert abs(_rkc_step_linear(-hf[k] * rho, int(sf[k]))) <= 1 + 1e-12


def _three_point_sum(t, g):
    """∫ g over the nodes t (the first step a trapezoid, as at a chunk start)."""
    h = np.diff(t)
    total = 0.5 * h[0] * (g[0] + g[1])
    for i in range(1, len(h)):
        ap, aa, ab = (float(x) for x in rkc.three_point(h[i], h[i - 1]))
        total += h[i] * (ap * g[i - 1] + aa * g[i] + ab * g[i + 1])
    return total


def test_three_point_quadrature_weights():
    """The variable-step rule of the σ harmonics, work and dissipation: Adams–Moulton's
    (−1, 8, 5)/12 on equal steps, the trapezoid without a previous point, exact for
    quadratics on unequal steps, and third order (the trapezoid: second) on a smooth
    periodic integrand over unequal steps, where the trapezoid's error made the G'_1
    floor of ~1.5e-8 at ω = 1e-5 (docs/integrators.md, "Quadrature")."""
    np.testing.assert_allclose([float(x) for x in rkc.three_point(0.3, 0.3)],
                               np.array([-1, 8, 5]) / 12, rtol=FEW_OPS_REL)
    np.testing.assert_allclose([float(x) for x in rkc.three_point(0.3, 0.1, False)],
                               [0, 0.5, 0.5])
    rng = np.random.default_rng(0)
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.2, 1.0, 40))])
    q = 1.0 - 2.0 * t + 0.7 * t**2
    exact = t[-1] - t[-1] ** 2 + 0.7 * t[-1] ** 3 / 3
    h = np.diff(t)
    exact_first = 0.5 * h[0] * (q[0] + q[1])  # the first step is a trapezoid, not exact
    first_err = exact_first - (h[0] - h[0] ** 2 + 0.7 * h[0] ** 3 / 3)
    assert abs(_three_point_sum(t, q) - exact - first_err) < 1e-10 * abs(exact)

    def errors(n):  # ∫_0^2π sin²θ dθ = π on n unequal steps (smoothly graded)
        u = np.linspace(0, 1, n + 1)
        t = 2 * np.pi * (u + 0.3 * np.sin(2 * np.pi * u) / (2 * np.pi))
        g = np.sin(t) ** 2
        trap = np.sum(0.5 * np.diff(t) * (g[1:] + g[:-1]))
        return abs(trap - np.pi), abs(_three_point_sum(t, g) - np.pi)

    (t1, q1), (t2, q2) = errors(200), errors(400)
    assert 1.8 < np.log2(t1 / t2) < 2.2, (t1, t2)  # trapezoid: second order
    assert np.log2(q1 / q2) > 2.8 and q2 < 0.3 * t2, (q1, q2)  # three-point: third


def test_atol_and_integrator_refused_with_a_clear_message():
    for bad in (0.0, -1e-8, 1e-3, 0.1, float("nan")):
        with pytest.raises(ParameterError, match=r"atol=.* is outside \(0, 0.001\)"):
            R.make_config(0.01, 1e-2, samples=1, integrator="rkc", atol=bad)
    with pytest.raises(ParameterError, match="integrator='rk4' is not one of"):
        R.make_config(0.01, 1e-2, samples=1, integrator="rk4")
    with pytest.raises(ParameterError, match="needs dynamics='overdamped'"):
        R.make_config(0.01, 1e-2, samples=1, integrator="rkc", dynamics="underdamped")
    # the default: RKC at atol 1e-8 for the overdamped model (docs/integrators.md,
    # "Default"), the fixed-step scheme for the underdamped one
    cfg = R.make_config(0.01, 1e-2, samples=1)
    assert cfg.integrator == "rkc" and cfg.atol == R.DEFAULT_ATOL == 1e-8
    assert R.make_config(0.01, 1e-2, samples=1, integrator="euler").integrator == "euler"
    assert R.make_config(0.01, 1e-2, samples=1, dynamics="underdamped").integrator == "euler"


def test_stiffness_bound_against_the_reference_spectrum(reference_packing):
    """ρ at the start: RHO_SAFETY (1.1) × the power-iteration λ_max, to be compared with
    the independent dense-Hessian λ_max of the reference packing (5.8515 k/ζ): an upper
    bound, and no looser than the safety factor."""
    import jax.numpy as jnp

    from jamshear.dynamics.overdamped import ListParams, System

    ref = reference_packing
    lam = ref["ref"]["static"]["lambda_max"]
    L = ref["L"]
    s0 = jnp.asarray(ref["positions"] / L)[None]
    sysm = System(jnp.array([L]), jnp.asarray(ref["diameters"])[None], jnp.array([0.01]),
                  jnp.ones(1), jnp.ones(1))
    st = rkc.rkc(1000, 0.05, ListParams(1.0, 0.3, 1024), 1e-8).init(s0, sysm)
    rho = float(st.rho[0])
    assert lam <= rho <= rkc.RHO_SAFETY * lam * (1 + 1e-3), (rho, lam)


# ------------------------------------------------------------------ engine invariants
# ω = 0.2 (629 grid steps per cycle): runs compile once (cached) and take seconds.

KW = dict(cycles=2, record_phases=32, chunk_steps=100)


@pytest.fixture(scope="module")
def small(reference_packing):
    pk = _pk(reference_packing, 2)
    both = _run(pk, [2e-3, 2e-2], 0.2, **KW)
    one = [_run(pk.select([b]), g, 0.2, **KW) for b, g in enumerate([2e-3, 2e-2])]
    return pk, both, one


def test_batch_of_mixed_gamma0_equals_one_by_one(small):
    _, both, one = small
    for key in ["G_storage_n", "G_loss_n", "fourier/a", "fourier/b", "fourier/R",
                "strobe_positions", "N_cc", "integrator/force_evaluations",
                "integrator/accepted_steps"]:
        joined = np.concatenate([o.data[key] for o in one])
        np.testing.assert_array_equal(both.data[key], joined, err_msg=key)
    a = both.attrs
    assert a["integrator"] == "rkc" and a["atol"] == R.DEFAULT_ATOL
    assert "rkc2" in a["scheme"]
    d = both.data
    # each sample took its own steps: the larger amplitude needs more evaluations
    assert d["integrator/force_evaluations"][1] > d["integrator/force_evaluations"][0]


def test_variable_step_energy_balance(small):
    """W = D + ΔU per cycle with three-point work and dissipation (Euler's left-point
    bookkeeping closes only to O(Δt): ~1e-3 at Δt = 0.05, tests/test_run.py)."""
    d = small[1].data
    W, D = d["energy/work"], d["energy/dissipated"]
    dU = np.diff(d["energy/potential"], axis=1)
    np.testing.assert_array_less(np.abs(W - D - dU) / D, 1e-5)


@pytest.mark.slow  # two Euler compilations
def test_rkc_matches_the_euler_limit_at_high_frequency(reference_packing, small):
    """ω = 0.2, γ0 = 2e-3 and 2e-2: G'_n, G''_n, Fourier coefficients and N_cc against
    the Δt → 0 limit of jamshear's Euler scheme (Richardson: 2 E(Δt/2) − E(Δt)); RKC
    must be at least as close as Euler Δt = 0.05 is."""
    pk, both, _ = small
    e1 = _run(pk, [2e-3, 2e-2], 0.2, integrator="euler", dt=0.05, **KW).data
    e2 = _run(pk, [2e-3, 2e-2], 0.2, integrator="euler", dt=0.025, **KW).data
    d = both.data
    for key in ("G_storage_n", "G_loss_n", "fourier/a", "fourier/b"):
        lim = 2 * e2[key] - e1[key]
        err_rkc = np.max(np.abs(d[key] - lim))
        err_euler = np.max(np.abs(e1[key] - lim))
        assert err_rkc <= err_euler, (key, err_rkc, err_euler)
    # contacts that open and close: counted at every stage, as Euler counts every step
    n_e = e2["N_cc"].astype(float)
    assert n_e[1] > 10
    np.testing.assert_allclose(d["N_cc"], n_e, rtol=0.1, atol=2)


def test_command_line_default_is_rkc_and_recorded(reference_packing, small, tmp_path):
    """`jamshear run` without --integrator integrates with RKC at atol 1e-8 and says so
    in the run file; its numbers are those of `integrator="rkc"` through the API."""
    import h5py

    from jamshear import cli
    from jamshear.io import write_packings

    pk, _, one = small
    write_packings(tmp_path / "p.h5", pk.select([1]), {}, {"N": 256})
    out = tmp_path / "r.h5"
    assert cli.main(["run", str(tmp_path / "p.h5"), "--gamma0", "2e-2", "--omega", "0.2",
                     "--cycles", "2", "--record-phases", "32", "--chunk-steps", "100",
                     "--record-cycles", "0", "--quiet", "--out", str(out)]) == 0
    with h5py.File(out) as f:
        assert f.attrs["integrator"] == "rkc" and f.attrs["atol"] == 1e-8
        assert "rkc2" in f.attrs["scheme"]
        for key in ("G_storage_n", "G_loss_n", "integrator/force_evaluations"):
            np.testing.assert_array_equal(f[key][()], one[1].data[key], err_msg=key)


def test_resume_is_bit_identical(reference_packing, small, tmp_path, monkeypatch):
    pk, _, one = small
    pk = pk.select([1])
    cfg = R.make_config(2e-2, 0.2, samples=1, integrator="rkc", record_cycles=0, **{
        k: v for k, v in KW.items()})
    ref = R.run(pk, cfg, progress=False)
    ckpt = tmp_path / "r.ckpt"
    calls = {"n": 0}
    real = R.save_checkpoint

    def save_then_signal(*a, **k):
        real(*a, **k)
        calls["n"] += 1
        if calls["n"] == 5:  # mid-cycle 1
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(R, "save_checkpoint", save_then_signal)
    with pytest.raises(R.Interrupted):
        R.run(pk, cfg, progress=False, checkpoint=ckpt, checkpoint_interval=0.0)
    monkeypatch.setattr(R, "save_checkpoint", real)
    res = R.run(pk, cfg, progress=False, checkpoint=ckpt, resume=True)
    for key, v in ref.data.items():
        np.testing.assert_array_equal(res.data[key], v, err_msg=key)


# ------------------------------------------------------------------ long validations


def _limit(pk, g0, omega, cycles, keys):
    e1 = _run(pk, g0, omega, integrator="euler", dt=0.05, cycles=cycles).data
    e2 = _run(pk, g0, omega, integrator="euler", dt=0.025, cycles=cycles).data
    return e1, {k: 2 * e2[k] - e1[k] for k in keys}


@pytest.mark.slow
@pytest.mark.parametrize("omega, cycles", [(1e-2, 2), (1e-3, 1)])
def test_paper_frequencies_against_the_euler_limit(reference_packing, omega, cycles):
    """Reference packing, γ0 = 0.01: G'_n, G''_n, dr and Fourier coefficients of RKC
    (atol 1e-8) at least as close to Euler's Δt → 0 limit as Euler Δt = 0.05."""
    pk = _pk(reference_packing)
    keys = ("G_storage_n", "G_loss_n", "fourier/a", "fourier/b", "dr")
    e1, lim = _limit(pk, 0.01, omega, cycles, keys)
    d = _run(pk, 0.01, omega, cycles=cycles).data
    for key in keys:
        err_rkc = np.max(np.abs(d[key] - lim[key]))
        err_euler = np.max(np.abs(e1[key] - lim[key]))
        assert err_rkc <= err_euler, (key, err_rkc, err_euler)
    assert d["integrator/force_evaluations"][0] < e1["integrator/force_evaluations"][0]


@pytest.mark.slow
def test_linear_response_closer_than_euler(reference_packing):
    """γ0 = 1e-6, ω = 1e-2, cycle 3 from rest: the exact linear response (independent
    Hessian code); Euler Δt = 0.05 is 1e-5 (G') and 1.6e-4 (G'') off."""
    lr = reference_packing["ref"]["linear_response_cycle3_from_rest"]
    pk = _pk(reference_packing)
    d = _run(pk, 1e-6, 1e-2, cycles=3).data
    e = _run(pk, 1e-6, 1e-2, integrator="euler", cycles=3).data
    for key, j in (("G_storage", 0), ("G_loss", 0)):
        exact = lr[key][j]
        assert abs(d[key][0] - exact) < abs(e[key][0] - exact), key
        assert abs(d[key][0] - exact) < 1e-5 * abs(exact) * 10


@pytest.mark.slow
def test_energy_balance_on_a_plastic_sample(reference_packing):
    pk = _pk(reference_packing)
    d = _run(pk, 0.08, 1e-2, cycles=2).data
    assert d["dr"][0, -1] > 1e-3  # plastic
    W, D = d["energy/work"][0], d["energy/dissipated"][0]
    dU = np.diff(d["energy/potential"][0])
    np.testing.assert_array_less(np.abs(W - D - dU) / D, 1e-4)


@pytest.mark.slow
def test_too_small_rho_is_caught_by_the_guard(reference_packing):
    """ρ deliberately 5× too small: the result stays close to the honest run's, without a
    fault. (Measured in CI: over this 1/8 cycle the run without the ρ guard rejected as
    many steps and ended as close — the error control's rejections alone catch the
    instability here, so the guard's own share is not shown by this test.)"""
    out = {}
    for name, kw in [("honest", {}), ("guarded", dict(rho_scale=0.2))]:
        o, _, fault = _direct(reference_packing, 0.01, 8, False, **kw)
        out[name] = (np.asarray(o.s), int(o.rejected), bool(fault), float(o.rho))
    L = reference_packing["L"]
    ok = out["honest"][0]
    d_guard = np.max(np.abs(out["guarded"][0] - ok)) * L
    assert d_guard < 1e-5 and not out["guarded"][2], out


@pytest.mark.slow
def test_errors_fall_with_atol_at_the_stated_order(reference_packing):
    """Global error of the positions at a fixed time against atol: reference packing,
    γ0 = 0.01, ω = 1e-4, from rest to t = T/32 (1963 τ0), against the same run at atol
    1e-12. Where atol sets the step (atol ≤ 1e-8 here: the mean accepted step stays
    below half the cap h_max = T/2000 = 31 τ0, checked) the error falls as atol^p with
    p = 2/3 (h ∝ atol^{1/3} from the third-order local error estimate, global error
    ∝ h²; docs/integrators.md). Measured: 3.6e-8, 8.2e-9, 1.5e-9 d0 at atol 1e-8, 1e-9,
    1e-10 (slopes 0.64, 0.73). At looser atol the cap binds and the error stops falling
    (~8e-8 at atol 1e-6 and 1e-7), which is why the range stops at 1e-8."""
    import jax
    import jax.numpy as jnp

    from jamshear import accumulate as A

    ref = reference_packing
    L = ref["L"]
    s0, sysm, lp = _sample(ref, 0.01)
    omega = 1e-4
    n_step = R.oscillation(omega, 0.05, 1).steps_per_cycle
    dt = 2 * math.pi / (omega * n_step)
    span = n_step // 32
    st = rkc.rkc(n_step, dt, lp, 1e-8)
    state = st.init(s0, sysm)
    acc = A.init(1, s0.shape[1], lp.capacity, 5)
    one = _unbatch((state, acc, sysm))
    f = jax.jit(lambda s, a, y, tol: st.advance(s, a, y, span, False, tol))
    tols = (1e-8, 1e-9, 1e-10)
    out = {tol: f(*one, jnp.asarray(tol)) for tol in (*tols, 1e-12)}
    s_ref = np.asarray(out[1e-12][0].s)
    h_max = 2 * math.pi / omega / rkc.MIN_STEPS_PER_CYCLE
    err = []
    for tol in tols:
        o, _, fault = out[tol]
        assert not bool(fault)
        assert span * dt / int(o.accepted) < 0.5 * h_max, (tol, int(o.accepted))
        err.append(np.sqrt(np.mean((np.asarray(o.s) - s_ref) ** 2)) * L)
    slopes = np.diff(np.log(err)) / np.diff(np.log(tols))
    assert np.all((0.5 < slopes) & (slopes < 0.85)), (slopes, err)  # 2/3 stated
    assert err[0] < 1e-7  # and the default atol's error is of the size of atol


@pytest.mark.slow
def test_two_host_devices_equal_one(reference_packing, tmp_path):
    """The sample axis sharded over 2 host devices gives the 1-device numbers (each
    sample's loop is the same program; only the flags are reduced across devices)."""
    import subprocess
    import sys
    import textwrap

    np.savez(tmp_path / "p.npz", positions=reference_packing["positions"],
             diameters=reference_packing["diameters"], L=reference_packing["L"])
    script = textwrap.dedent("""
        import sys, jax, numpy as np
        jax.config.update("jax_enable_x64", True)
        from jamshear import oscillatory as R
        from jamshear.io import Packings
        d = np.load(sys.argv[1])
        pk = Packings(np.repeat(d["positions"][None], 2, 0),
                      np.repeat(d["diameters"][None], 2, 0), np.full(2, float(d["L"])),
                      np.full(2, 0.87))
        cfg = R.make_config([2e-3, 2e-2], 0.2, samples=2, cycles=1, record_cycles=0,
                            integrator="rkc")
        res = R.run(pk, cfg, progress=False)
        np.savez(sys.argv[2], devices=res.attrs["devices"], G=res.data["G_storage_n"],
                 Gpp=res.data["G_loss_n"], a=res.data["fourier/a"],
                 nfev=res.data["integrator/force_evaluations"])
    """)
    out = {}
    for n_dev in (1, 2):
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        if n_dev == 2:
            env["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
        f = tmp_path / f"d{n_dev}.npz"
        r = subprocess.run([sys.executable, "-c", script, str(tmp_path / "p.npz"), str(f)],
                           env=env, capture_output=True, text=True, timeout=1200)
        assert r.returncode == 0, r.stderr
        out[n_dev] = np.load(f)
    assert int(out[2]["devices"]) == 2
    for k in ("G", "Gpp", "a", "nfev"):
        np.testing.assert_array_equal(out[2][k], out[1][k], err_msg=k)


def _direct(ref, gamma0, n_frac, measure, atol=1e-8, **kw):
    """One sample of the reference packing at ``gamma0``, ω = 1e-3, ``1/n_frac`` of a
    cycle from rest through :func:`rkc.rkc` directly (``kw``: its test options):
    ``(state, accumulators, fault)`` of the sample."""
    import jax

    from jamshear import accumulate as A

    s0, sysm, lp = _sample(ref, gamma0)
    n_step = R.oscillation(1e-3, 0.05, 1).steps_per_cycle
    dt = 2 * math.pi / (1e-3 * n_step)
    st = rkc.rkc(n_step, dt, lp, atol, **kw)
    state = st.init(s0, sysm)
    acc = A.init(1, s0.shape[1], lp.capacity, 5)
    one = _unbatch((state, acc, sysm))
    return jax.jit(lambda s, a, y: st.advance(s, a, y, n_step // n_frac, measure))(*one)


def _advance_stretch(ref, n_frac, **kw):
    """:func:`_direct` at γ0 = 0.02 with the measured sums: (positions, σ sums, toggles,
    counters)."""
    o, a, fault = _direct(ref, 0.02, n_frac, True, **kw)
    assert not bool(fault)
    return (np.asarray(o.s), np.asarray(a.sum_sin), np.asarray(a.toggles),
            int(o.nfev), int(o.accepted), int(o.rejected))


def _assert_as_close(on, off, tight, L):
    """The positions (in d0) and σ sums of stretch ``on`` within twice the distance of
    ``off`` from ``tight`` (outputs of :func:`_advance_stretch`)."""
    for k, scale in ((0, L), (1, 1.0)):
        e_off = np.max(np.abs(off[k] - tight[k])) * scale
        e_on = np.max(np.abs(on[k] - tight[k])) * scale
        assert e_on < 2 * e_off + 1e-12, (k, e_on, e_off)


def test_two_stages_per_iteration_are_the_same_arithmetic(reference_packing, monkeypatch):
    """The stage loop that writes Y_j over Y_{j−2} (no rotating carry, rkc.STAGE_PAIRS)
    does the operations of the one-stage loop in the same order: the same bits."""
    runs = []
    for flag in (False, True):
        monkeypatch.setattr(rkc, "STAGE_PAIRS", flag)
        runs.append(_advance_stretch(reference_packing, 16))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_kink_lock_cuts_rejections_and_keeps_the_answer(reference_packing):
    """The kink lock (a rejected step across a contact change retried to end in the
    toggle's stage bracket; contact changes not predicted) rejects fewer steps across
    the contact changes of a quarter cycle at γ0 = 0.02, and the positions and σ sums
    stay as close to a tight run (atol 1e-11) as the controller without it."""
    tight = _advance_stretch(reference_packing, 4, atol=1e-11, kink_lock=None,
                             predict=False)
    off = _advance_stretch(reference_packing, 4, kink_lock=None, predict=False)
    on = _advance_stretch(reference_packing, 4, predict=False)
    assert off[2].sum() > 0  # contacts do change in this stretch
    assert on[5] < off[5], (on[3:], off[3:])
    _assert_as_close(on, off, tight, reference_packing["L"])


@pytest.mark.slow
def test_predicted_contact_changes_cut_rejections_and_evaluations(reference_packing):
    """Steps that end at the contact change predicted from the overlaps' secant
    (:func:`rkc.next_toggle`) reject fewer steps and take fewer force
    evaluations over the contact changes of a quarter cycle at γ0 = 0.02, and the
    positions and σ sums stay as close to a tight run (atol 1e-11, no prediction)."""
    tight = _advance_stretch(reference_packing, 4, atol=1e-11, predict=False)
    off = _advance_stretch(reference_packing, 4, predict=False)
    on = _advance_stretch(reference_packing, 4)
    assert off[2].sum() > 0  # contacts do change in this stretch
    assert on[5] < off[5] and on[3] < off[3], (on[3:], off[3:])
    _assert_as_close(on, off, tight, reference_packing["L"])


@pytest.mark.slow
def test_stage_fitting_cuts_evaluations_and_keeps_the_answer(reference_packing):
    """Steps shortened to one stage fewer where that is cheaper per unit time
    (rkc.fit_stages) take fewer force evaluations over a quarter cycle with contact
    changes, and the positions and σ sums stay as close to a tight run (atol 1e-11)."""
    tight = _advance_stretch(reference_packing, 4, atol=1e-11, stage_fit=False)
    off = _advance_stretch(reference_packing, 4, stage_fit=False)
    on = _advance_stretch(reference_packing, 4)
    assert off[2].sum() > 0  # contacts do change in this stretch
    assert on[3] < off[3], (on[3:], off[3:])
    _assert_as_close(on, off, tight, reference_packing["L"])


def test_next_toggle_finds_the_first_contact_change_of_a_motion(reference_packing):
    """The secant prediction of the first contact change (rkc.next_toggle, from the
    overlaps now and a short time k earlier) against the change itself, found by scanning
    the overlaps ``d_ij − |Δr|`` of the straight motion ``s + v t`` (energy.separations:
    not the code under test) on a fine grid of times."""
    import jax.numpy as jnp

    from jamshear import energy as E
    from jamshear import pairs as P

    L = reference_packing["L"]
    s = jnp.asarray(reference_packing["positions"] / L)
    d = jnp.asarray(reference_packing["diameters"])
    pl = P.build(s, d, L, 0.0, float(d.max()) + 0.3, 1024)
    v = jnp.asarray(np.random.default_rng(5).normal(0.0, 1e-3, s.shape))
    mask = np.asarray(pl.mask)

    def overlaps(t):
        dr = np.asarray(E.separations(s + v * t, pl, L, 0.0))
        return np.asarray(pl.dij) - np.linalg.norm(dr, axis=-1)

    k = 1e-4
    got = float(rkc.next_toggle(jnp.asarray(overlaps(0.0)), jnp.asarray(overlaps(-k)), k,
                                pl.mask))
    ts = np.linspace(0.0, 2.0 * got, 4001)[1:]
    sign0 = overlaps(0.0)[mask] > 0
    first = next(t for t in ts if np.any((overlaps(t)[mask] > 0) != sign0))
    assert abs(first - got) <= 2 * (ts[1] - ts[0]) + 1e-3 * got, (got, first)
    # nothing approaching a change (no motion): none predicted
    same = jnp.asarray(overlaps(0.0))
    assert np.isinf(float(rkc.next_toggle(same, same, k, pl.mask)))


def test_schedule_as_data_takes_the_steps_of_the_compiled_in_schedule(reference_packing):
    """The engine's RKC program takes ``(n_step, Δt_eff, atol)`` as data
    (:func:`rkc.shared`), so one compilation serves every ω and tolerance. A stretch
    advanced by it at two frequencies and tolerances takes the steps of the stepper with
    the schedule compiled in (:func:`rkc.rkc`): the same accepted and rejected steps and
    evaluations, and the same end state up to rounding (XLA rewrites a division by a
    constant as a product with its reciprocal, so the bits may differ). A schedule read
    wrongly (Δt_eff for n_step, another atol) takes other steps. One compilation of
    each."""
    import jax
    import jax.numpy as jnp

    from jamshear import accumulate as A

    s0, sysm, lp = _sample(reference_packing, 0.02)
    shared = rkc.shared(lp)
    init = jax.jit(lambda s, y, sched: shared.init(s, y, sched=sched))
    adv = jax.jit(lambda s, a, y, span, sched: shared.advance(s, a, y, span, True,
                                                              sched=sched))
    acc = A.init(1, s0.shape[1], lp.capacity, 5)
    one = _unbatch
    for omega, atol in ((1e-3, 1e-8), (1e-2, 1e-9)):
        n_step = R.oscillation(omega, 0.05, 1).steps_per_cycle
        dt = 2 * math.pi / (omega * n_step)
        span = n_step // 16
        st = rkc.rkc(n_step, dt, lp, atol)
        sched = jnp.asarray([n_step, dt, atol])
        s_c, a_c, f_c = jax.jit(lambda s, a, y: st.advance(s, a, y, span, True))(
            *one((st.init(s0, sysm), acc, sysm)))
        s_d, a_d, f_d = adv(*one((init(s0, sysm, sched), acc, sysm)), span, sched)
        assert not bool(f_c) and not bool(f_d)
        for f in ("accepted", "rejected", "nfev", "max_stages"):
            assert int(getattr(s_d, f)) == int(getattr(s_c, f)), (omega, f)
        assert int(s_c.accepted) > 20
        np.testing.assert_allclose(np.asarray(s_d.s), np.asarray(s_c.s), rtol=0, atol=1e-13)
        for f in ("sum_sin", "sum_cos", "sum_diag"):
            np.testing.assert_allclose(np.asarray(getattr(a_d, f)),
                                       np.asarray(getattr(a_c, f)), rtol=1e-11, atol=1e-15)
        np.testing.assert_array_equal(np.asarray(a_d.toggles), np.asarray(a_c.toggles))
        wrong, _, _ = adv(*one((init(s0, sysm, sched), acc, sysm)), span,
                          jnp.asarray([n_step, dt, 10 * atol]))
        assert int(wrong.nfev) < int(s_c.nfev)  # a looser tolerance is seen
    assert init._cache_size() == 1 and adv._cache_size() == 1


def test_step_log_accounts_for_every_step_and_leaves_the_numbers(reference_packing):
    """``rkc(..., log=StepLog())`` records every step (one record per accepted or
    rejected step, in order): its accepted steps tile the chunk's time, their stages,
    the ρ probes, the rebuilds and the chunk's first evaluation add up to the stepper's
    own evaluation counter, their toggles to the measured cycle's, every accepted error
    is within the tolerance; and the logged run's state and sums are bit-equal to the
    unlogged one's (the host callback observes, it does not change the program's
    arithmetic)."""
    import jax
    import jax.numpy as jnp

    from jamshear import accumulate as A

    s0, sysm, lp = _sample(reference_packing, 0.01)
    omega = 1e-2
    n_step = R.oscillation(omega, 0.05, 1).steps_per_cycle
    dt = 2 * math.pi / (omega * n_step)
    span = n_step // 4
    log = rkc.StepLog()
    runs = {}
    for name, kw in (("plain", {}), ("logged", {"log": log})):
        st = rkc.rkc(n_step, dt, lp, 1e-8, **kw)
        state = st.init(s0, sysm)
        acc = A.init(1, s0.shape[1], lp.capacity, 5)
        one = _unbatch((state, acc, sysm))
        runs[name] = jax.block_until_ready(
            jax.jit(lambda s, a, y, st=st: st.advance(s, a, y, span, True))(*one))
        start = one[0]
    (p_st, p_acc, _), (l_st, l_acc, fault) = runs["plain"], runs["logged"]
    assert not bool(fault)
    for x, y in zip(jax.tree.leaves((p_st, p_acc)), jax.tree.leaves((l_st, l_acc))):
        assert bool(jnp.array_equal(x, y))
    t = log.table()
    acc_m = t["accepted"] > 0
    n_acc = int(l_st.accepted - start.accepted)
    n_rej = int(l_st.rejected - start.rejected)
    assert len(t["h"]) == n_acc + n_rej and int(acc_m.sum()) == n_acc
    assert math.isclose(float(t["h"][acc_m].sum()), span * dt, rel_tol=1e-12)
    ends = t["t"][acc_m] + t["h"][acc_m]  # each accepted step starts where the last ended
    np.testing.assert_allclose(t["t"][acc_m][1:], ends[:-1], rtol=1e-13, atol=1e-9)
    assert np.all(t["err"][acc_m] <= 1.0)
    fev = int(l_st.nfev - start.nfev)
    counted = int(t["stages"].sum() + t["probe"].sum()) + 1  # + the chunk's first
    rebuilds = int(t["rebuild"].sum())
    # a rebuild flagged by the chunk's last step happens at the next chunk's start
    assert counted + rebuilds - 1 <= fev <= counted + rebuilds, (fev, counted, rebuilds)
    # (this quarter cycle needs no rebuild, so the per-pair toggles, which a rebuild
    # drops for the pairs that leave the list, are all still there)
    assert rebuilds == 0
    assert int(t["toggles"][acc_m].sum()) == int(jnp.sum(l_acc.toggles)) > 0
