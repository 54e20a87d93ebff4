"""Underdamped SLLOD + dashpot dynamics (docs/model.md §9, issue 6).

Independent references: the closed-form restitution coefficient (checked against a
numerical ODE solution), exact free flight, exact Hamiltonian properties of leapfrog,
the continuous energy balance, and the linear response of the linearised SLLOD model
built here by autodiff of the energy and of a Rayleigh dissipation function (no
integrator code involved).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jamshear import energy as E
from jamshear import pairs as P
from jamshear import oscillatory as R
from jamshear.dynamics import underdamped as U
from jamshear.dynamics.overdamped import ListParams, System
from jamshear.engine import batch_step
from jamshear.io import Packings
from jamshear.protocol import oscillation
from tolerances import POSITION_ABS, ROUNDOFF_ABS

# |e(Δt) − e| ≤ C_E (2ηΔt/m) e: the dashpot force jumps by η v⁽ⁿ⁾ when the contact opens,
# so the last in-contact step mis-times an impulse ≤ η v_out Δt on the reduced mass m/2.
C_E = 1.2
# Energy balance over one cycle at Δt = 0.05 (O(Δt²), measured 5.7e-4 relative to W).
BALANCE_REL = 2e-3
# Linear response vs simulation at γ0 = 1e-6 from rest (measured ~1e-7 at ω = 1e-2).
LR_REL_G1, LR_REL_G2 = 1e-4, 2e-3


@pytest.fixture(scope="module")
def packing32():
    from jamshear.packing import prepare

    pk, _, _ = prepare(32, 0.87, 1, seed=1)
    return pk


def _system(pk, gamma0=0.0):
    return System(jnp.asarray(pk.box_size), jnp.asarray(pk.diameters),
                  jnp.full((pk.n_samples,), gamma0), jnp.ones(pk.n_samples),
                  jnp.ones(pk.n_samples))


def _lp(pk):
    return ListParams(float(np.max(pk.diameters)), 0.3, 256)


def _s0(pk):
    return jnp.asarray(pk.positions / pk.box_size[:, None, None])


def underdamped_modulus(positions, diameters, L, omegas, mass=1.0, eta=1.0, k=1.0):
    """Steady G*(ω) of SLLOD + dashpot linearised about a relaxed packing.

    ``m ü = −H u − D u̇ − (Ξ + Ξ_d ∂_t) γ``, ``L² σ = Ξ·u + Ξ_d·u̇ + L²(G_aff γ + η_aff γ̇)``
    with D, Ξ_d, η_aff the second derivatives of the Rayleigh function
    ``R = ½η Σ_contacts ((u̇_ij + γ̇ y_ij e_x)·n̂_ij)²``:
    ``G* = G_aff + iωη_aff − (1/L²)(Ξ + iωΞ_d)ᵀ (H − mω² + iωD)⁻¹ (Ξ + iωΞ_d)``.
    """
    s = jnp.asarray(positions / L)
    diameters = jnp.asarray(diameters)
    r_list = float(diameters.max()) + 0.3
    pairs = P.build(s, diameters, L, 0.0, r_list,
                    P.suggest_capacity(P.count_candidates(s, L, 0.0, r_list)))
    u0 = L * s

    def Uf(u, g):
        return E.energy(u / L, pairs, L, g, k)

    H = jax.hessian(Uf, 0)(u0, 0.0).reshape(u0.size, u0.size)
    Xi = jax.jacfwd(jax.grad(Uf, 0), 1)(u0, 0.0).reshape(-1)
    G_aff = float(jax.grad(jax.grad(Uf, 1), 1)(u0, 0.0)) / L**2
    dr, r, _, _, contact = E.pair_terms(s, pairs, L, 0.0, k)
    nhat = jnp.where(contact[:, None], dr / r[:, None], 0.0)

    def Rf(w, g):
        w = w.reshape(u0.shape)
        v = (E.gather(w, pairs.i) - E.gather(w, pairs.j)).at[:, 0].add(g * dr[:, 1])
        return 0.5 * eta * jnp.sum(jnp.sum(v * nhat, -1) ** 2)

    w0 = jnp.zeros(u0.size)
    D = np.asarray(jax.hessian(Rf, 0)(w0, 0.0))
    Xd = np.asarray(jax.jacfwd(jax.grad(Rf, 0), 1)(w0, 0.0))
    eta_aff = float(jax.grad(jax.grad(Rf, 1), 1)(w0, 0.0)) / L**2
    H, Xi = np.asarray(H), np.asarray(Xi)
    out = []
    for om in omegas:
        A = H - mass * om**2 * np.eye(len(Xi)) + 1j * om * D
        b = Xi + 1j * om * Xd
        out.append(G_aff + 1j * om * eta_aff - b @ np.linalg.solve(A, b) / L**2)
    return np.array(out)


# ------------------------------------------------------------------ binary collision


@pytest.mark.parametrize("eta", [0.3, 1.0, 1.3])
def test_restitution_formula_matches_ode(eta):
    from scipy.integrate import solve_ivp

    mu, k = 0.5, 1.0  # reduced mass of two m = 1 disks

    def rhs(t, y):
        return [y[1], -(k * y[0] + eta * y[1]) / mu]

    def leave(t, y):
        return y[0]

    leave.terminal, leave.direction = True, -1
    sol = solve_ivp(rhs, (0, 50), [0.0, 1.0], events=leave, rtol=1e-12, atol=1e-14,
                    first_step=1e-6)
    e_ode = -sol.y_events[0][0][1]
    assert U.restitution(1.0, k, eta) == pytest.approx(e_ode, rel=1e-8)


def test_restitution_of_paper_damping_is_0043():
    assert U.restitution() == pytest.approx(math.exp(-math.pi), rel=1e-14)
    assert round(U.restitution(), 3) == 0.043


def _collide(dt, eta=1.0, v=0.1):
    """Head-on collision of two unit disks (m = 1), returns v_out/v_in."""
    L, gap = 20.0, 0.2
    s = jnp.asarray(np.array([[[8.0, 10.0], [9.0 + gap, 10.0]]]) / L)
    system = System(jnp.array([L]), jnp.ones((1, 2)), jnp.zeros(1), jnp.ones(1),
                    jnp.ones(1))
    st = U.underdamped(1000, dt, ListParams(1.0, 0.5, 8), eta=eta)
    state = st.init(s, system, p=jnp.array([[[v, 0.0], [-v, 0.0]]]))
    n = int(round((gap / (2 * v) + math.pi + 3) / dt))
    state = jax.lax.fori_loop(0, n, lambda i, c: batch_step(st)(c, system)[0], state)
    assert not bool(jnp.any(E.contact_mask(state.s, state.pairs, system.L, 0.0)))
    p = state.p[0]
    return float(-(p[0, 0] - p[1, 0]) / (2 * v))


@pytest.mark.parametrize("dt", [0.05, 0.025, 0.0125])
def test_head_on_collision_restitution(dt):
    e = U.restitution()
    assert abs(_collide(dt) - e) <= C_E * 2 * dt * e


# ------------------------------------------------------------------ Hamiltonian limit


def test_leapfrog_time_reversible(packing32):
    pk = packing32
    system, s0, dt, n = _system(pk), _s0(pk), 0.05, 400
    st = U.underdamped(1000, dt, _lp(pk), eta=0.0)
    p0 = 1e-2 * jax.random.normal(jax.random.PRNGKey(3), s0.shape)
    state = st.init(s0, system, p=p0)
    run_n = jax.jit(lambda c: jax.lax.fori_loop(0, n, lambda i, x: batch_step(st)(x, system)[0], c))
    fwd = run_n(state)
    assert float(jnp.max(jnp.abs(fwd.s - s0))) * pk.box_size[0] > 1e-2  # it moved
    # reversal of kick–drift leapfrog: p_{n−½} → −p_{n+½} = −(p_{n−½} + Δt F_n)
    flip = lambda c: c._replace(p=-(c.p + dt * E.forces(c.s, c.pairs, system.L, 0.0)))  # noqa: E731
    back = run_n(flip(fwd))
    assert float(jnp.max(jnp.abs(back.s - s0))) * pk.box_size[0] < 1e-10
    np.testing.assert_allclose(np.asarray(flip(back).p), np.asarray(p0), atol=POSITION_ABS)


def test_energy_conserved_to_second_order(packing32):
    pk = packing32
    system, s0 = _system(pk), _s0(pk)
    p0 = 1e-2 * jax.random.normal(jax.random.PRNGKey(3), s0.shape)
    errs, dts = [], [0.05, 0.025, 0.0125]
    for dt in dts:
        st = U.underdamped(1000, dt, _lp(pk), eta=0.0)

        def body(c, _):
            u = E.energy(c.s, c.pairs, system.L, 0.0)
            c, aux, _ = batch_step(st)(c, system)
            return c, u + aux.diag[:, 2]

        _, H = jax.lax.scan(body, st.init(s0, system, p=p0), None, length=int(10 / dt))
        errs.append(float(jnp.max(jnp.abs(H - H[0]))))
    order = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert 1.8 < order < 2.2, (errs, order)


# ------------------------------------------------------------------ shear kinematics


def _dilute():
    L = 20.0
    r = np.array([[1.0, 2.0], [7.0, 15.0], [13.0, 9.0], [18.0, 19.5]])
    diam = jnp.ones((4,))
    s = jnp.asarray(r / L)
    pairs = P.build(s, diam, L, 0.0, 1.3, 8)
    return L, s, pairs


def test_dilute_sllod_is_affine_at_rest():
    L, s, pairs = _dilute()
    p = jnp.zeros_like(s)
    gdot, dt = 0.01, 0.05
    s_n = s
    for n in range(40):
        out = U.kick_drift(s_n, p, pairs, L, 1.0, gdot * n * dt, gdot, gdot * (n + 0.5) * dt,
                           dt)
        s_n, p = out.s, out.p
        assert float(jnp.max(jnp.abs(p))) == 0.0
    gamma = gdot * 40 * dt
    r = np.asarray(s_n) * L
    x_aff = np.asarray(s)[:, 0] * L + gamma * np.asarray(s)[:, 1] * L
    np.testing.assert_allclose(r[:, 0] + gamma * r[:, 1], x_aff, atol=ROUNDOFF_ABS)
    np.testing.assert_allclose(r[:, 1], np.asarray(s)[:, 1] * L, atol=ROUNDOFF_ABS)


def test_dilute_sllod_free_flight_is_straight_in_lab_frame():
    """dr/dt = γ̇ y e_x + p/m, dp_x/dt = −γ̇ p_y: a free particle moves uniformly in
    the lab; p_{−½} is the peculiar momentum that gives lab velocity V at t = 0."""
    L, s, pairs = _dilute()
    gdot, dt, m = 0.02, 0.05, 1.0
    V = jnp.array([[0.3, -0.1], [-0.2, 0.25], [0.05, 0.1], [0.0, -0.3]])
    r0 = s * L
    p = m * (V - gdot * r0[:, 1:2] * jnp.array([1.0, 0.0])) + 0.5 * dt * gdot * m * (
        V[:, 1:2] * jnp.array([1.0, 0.0]))
    s_n = s
    for n in range(60):
        out = U.kick_drift(s_n, p, pairs, L, 1.0, gdot * n * dt, gdot, gdot * (n + 0.5) * dt,
                           dt, mass=m)
        s_n, p = out.s, out.p
    gamma = gdot * 60 * dt
    x = L * (s_n[:, 0] + gamma * s_n[:, 1])
    y = L * s_n[:, 1]
    t = 60 * dt
    np.testing.assert_allclose(np.asarray(x), np.asarray(r0[:, 0] + V[:, 0] * t), atol=POSITION_ABS)
    np.testing.assert_allclose(np.asarray(y), np.asarray(r0[:, 1] + V[:, 1] * t), atol=POSITION_ABS)


def test_damping_across_lees_edwards_boundary():
    """Two disks touching through the y boundary, both at rest with the flow (p = 0):
    their normal relative velocity is the image's streaming velocity γ̇ y_ij x_ij/r with
    the minimum-image y_ij; it gives the damping force and the dissipative stress."""
    L, gdot, dt, eta = 10.0, 0.03, 0.05, 0.7
    r = np.array([[3.0, 0.2], [3.6, L - 0.5]])  # r_01 = (−0.6, 0.7) through the boundary
    s = jnp.asarray(r / L)
    pairs = P.build(s, jnp.ones(2), L, 0.0, 1.3, 4)
    out = U.kick_drift(s, jnp.zeros_like(s), pairs, L, 0.0, 0.0, gdot, 0.0, dt, eta=eta,
                       predict=False)
    rij = np.array([-0.6, 0.7])
    d = np.linalg.norm(rij)
    vn = gdot * rij[1] * rij[0] / d
    f0 = -eta * vn * rij / d
    p1 = dt * np.array([f0, -f0])
    p1[:, 0] -= dt * gdot * 0.5 * p1[:, 1]  # SLLOD −γ̇ p_y e_x at the mean p_y of the kick
    np.testing.assert_allclose(np.asarray(out.p), p1, atol=1e-15)
    pn = 0.5 * p1
    sigma = (rij[0] * rij[1] * eta * vn / d - np.sum(pn[:, 0] * pn[:, 1])) / L**2
    assert float(out.sigma) == pytest.approx(sigma, rel=1e-12)
    assert float(out.dissipated) == pytest.approx(dt * eta * vn**2, rel=1e-12)


# ------------------------------------------------------------------ energy balance


def _cycle_balance(pk, g0, omega, dt):
    osc = oscillation(omega, dt, 1)
    n = osc.steps_per_cycle
    system = _system(pk, g0)
    st = U.underdamped(n, osc.dt_eff, _lp(pk))
    state = st.init(_s0(pk), system)
    pairs0 = state.pairs

    def body(c, _):
        c, aux, _ = batch_step(st)(c, system)
        return c, aux.diag

    state, diag = jax.lax.scan(body, state, None, length=n)
    W, D = (float(jnp.sum(diag[:, 0, i])) for i in (0, 1))
    dU = float((E.energy(state.s, state.pairs, system.L, 0.0)
                - E.energy(_s0(pk), pairs0, system.L, 0.0))[0])
    K1 = float(batch_step(st)(state, system)[1].diag[0, 2])  # K at the cycle end; K_0 = 0
    return W, W - D - dU - K1


def test_energy_balance_over_one_cycle(packing32):
    W, res = _cycle_balance(packing32, 0.01, 0.1, 0.05)
    W2, res2 = _cycle_balance(packing32, 0.01, 0.1, 0.025)
    assert W > 0 and abs(res) < BALANCE_REL * W
    assert abs(res2) < abs(res) / 3  # second order in Δt


# ------------------------------------------------------------------ through the runner


def test_run_end_to_end_matches_linear_response(packing32):
    pk = packing32
    cfg = R.make_config(1e-6, 0.05, samples=1, cycles=3, dynamics="underdamped",
                        record_cycles=1, record_phases=16)
    res = R.run(pk, cfg, progress=False)
    d = res.data
    assert res.attrs["dynamics"] == "underdamped"
    G = underdamped_modulus(pk.positions[0], pk.diameters[0], float(pk.box_size[0]),
                            [0.05])[0]
    assert d["G_storage"][0] == pytest.approx(G.real, rel=LR_REL_G1)
    assert d["G_loss"][0] == pytest.approx(G.imag, rel=LR_REL_G2)
    W, D = d["energy/work"][0], d["energy/dissipated"][0]
    dU = np.diff(d["energy/potential"][0])
    assert np.all(np.abs(W[1:] - D[1:] - dU[1:]) < 1e-2 * W[1:])  # ΔK ≪ W after cycle 1
    assert np.all(d["energy/kinetic_sum"][0] > 0)


# ------------------------------------------------------------------ slow validations


@pytest.fixture(scope="module")
def reference_packings(reference_packing):
    ref = reference_packing
    L = ref["L"]
    phi = np.sum(np.pi * ref["diameters"] ** 2 / 4) / L**2
    return Packings(ref["positions"][None], ref["diameters"][None], np.array([L]),
                    np.array([phi]))


def _moduli(pk, dynamics, omega, cycles, gamma0=1e-6):
    cfg = R.make_config(gamma0, omega, samples=1, cycles=cycles, dynamics=dynamics,
                        record_cycles=0, K=3, integrator="euler")  # overdamped: the paper's
    d = R.run(pk, cfg, progress=False).data
    a = np.mean(np.linalg.norm(d["fourier/a"][0], axis=-1), axis=-1)  # a⁽ⁿ⁾, n = 1..K
    b = np.mean(np.linalg.norm(d["fourier/b"][0], axis=-1), axis=-1)
    return d["G_storage"][0], d["G_loss"][0], a, b


@pytest.mark.slow
def test_quasistatic_underdamped_modulus_is_static(reference_packing, reference_packings,
                                                   capsys):
    """Issue 6 check at ω = 1e-3 (the issue's CLI check uses 1e-4): G' within 2 % of the
    independent Hessian G_static, 0 < G'' ≪ G', and both equal the linearised SLLOD."""
    G_static = reference_packing["ref"]["static"]["G_static"]
    G1, G2, _, _ = _moduli(reference_packings, "underdamped", 1e-3, 2)
    assert abs(G1 / G_static - 1) < 0.02
    assert 0 < G2 < 0.02 * G1
    ref = reference_packing
    G = underdamped_modulus(ref["positions"], ref["diameters"], ref["L"], [1e-3])[0]
    with capsys.disabled():
        print(f"\nunderdamped ω = 1e-3: G' = {G1:.8f}, G'' = {G2:.8f}; LR {G:.8f}; "
              f"G_static {G_static:.8f}")
    assert G1 == pytest.approx(G.real, rel=LR_REL_G1)
    assert G2 == pytest.approx(G.imag, rel=LR_REL_G2)


@pytest.mark.slow
def test_supplement_comparison_underdamped_vs_overdamped(reference_packing,
                                                         reference_packings, capsys):
    """Supplement-style comparison at γ0 = 1e-6, ω = 1e-2, 3 cycles: each dynamics
    against its own independent linear response; printed table for the docs."""
    ref = reference_packing
    rows = {dyn: _moduli(reference_packings, dyn, 1e-2, 3) for dyn in ("underdamped",
                                                                      "overdamped")}
    G_ud = underdamped_modulus(ref["positions"], ref["diameters"], ref["L"], [1e-2])[0]
    lr_od = ref["ref"]["linear_response_cycle3_from_rest"]
    G_od = complex(lr_od["G_storage"][0], lr_od["G_loss"][0])
    with capsys.disabled():
        print("\ndynamics     G'          G''         a1          b1          a2")
        for dyn, (g1, g2, a, b) in rows.items():
            print(f"{dyn:12s} {g1:.8f} {g2:.8f} {a[0]:.4e} {b[0]:.4e} {a[1]:.4e}")
        print(f"LR under     {G_ud.real:.8f} {G_ud.imag:.8f}")
        print(f"LR over      {G_od.real:.8f} {G_od.imag:.8f}")
    g1, g2 = rows["underdamped"][:2]
    assert g1 == pytest.approx(G_ud.real, rel=LR_REL_G1)
    assert g2 == pytest.approx(G_ud.imag, rel=LR_REL_G2)
    g1, g2 = rows["overdamped"][:2]
    assert g1 == pytest.approx(G_od.real, rel=1e-3)  # Euler O(Δt) (docs/model.md §2)
    assert g2 == pytest.approx(G_od.imag, rel=1e-3)
    # contact-only damping dissipates far less than the background drag
    assert rows["underdamped"][1] < 0.2 * rows["overdamped"][1]
