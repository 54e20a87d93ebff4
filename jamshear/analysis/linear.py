"""Exact small-strain linear response of a relaxed packing (docs/model.md §10).

Quantities (one sample, lab frame, pairs counted once):

* Hessian ``H = ∂²U/∂r∂r`` (2N × 2N, dof order ``x0, y0, x1, y1, …``),
* ``Ξ = ∂²U/∂r∂γ`` (2N): change of ``∂U/∂r`` under an *affine* simple shear δγ,
* ``G_aff = (1/L²) ∂²U/∂γ²`` at fixed fractional positions (the Born term),

all by autodiff of :func:`jamshear.energy.energy` through ``r = B(γ) s`` explicitly:
``∂U/∂r = grad_r energy(to_fractional(r, L, γ), pairs, L, γ, k)``, differentiated once
more in ``r`` (H) and along the affine shear ``r = B(γ + δγ) s`` at fixed ``s`` (Ξ).
(docs/model.md §12: ∂/∂s is not ∂/∂r; the tests check ``H`` and ``Ξ`` at γ ≠ 0 against finite
differences of the hand-written forces.)

Overdamped dynamics linearised about equilibrium, ``ζ du/dt = −H u − Ξ γ(t)`` with ``u``
the non-affine displacement and ``δσ = (1/L²)(L² G_aff γ + Ξ·u)``, give for
``γ = γ0 sin ωt`` and ``σ = γ0 (G' sin ωt + G'' cos ωt)``::

    G*(ω) = G_aff − (1/L²) Ξᵀ (H + iωζ)⁻¹ Ξ
    G'(ω)  = G_aff − (1/L²) Σ_k c_k² λ_k / (λ_k² + ω²ζ²),   c_k = Ξ·e_k
    G''(ω) = (1/L²) Σ_k c_k² ωζ / (λ_k² + ω²ζ²)   (∝ ω as ω → 0: Kelvin–Voigt)
    G_static = G'(0) = G_aff − (1/L²) Ξᵀ H⁺ Ξ

with the sums over the non-zero modes (λ_k, e_k) of ``H``.

Rattlers and zero modes. Rattlers are found iteratively (:func:`jamshear.energy.rattlers`:
particles with < 3 contacts, removing their contacts and repeating). They are removed as
particles: their 2 dofs are dropped and every pair touching a rattler is masked out of
``U`` before differentiating (also for ``G_aff``; in a stable relaxed packing rattlers
carry no overlapping contact, so this changes nothing there — ``rattler_contacts``
reports the count). The remaining M particles keep the exact translation invariance
``H t = 0`` and ``Ξ·t = 0`` for the two uniform translations ``t_x, t_y``. These are
projected out exactly with the block Householder reflection ``W = I − 2 V Vᵀ`` whose
columns 0 and M are ``t_x/√M`` and ``t_y/√M``: the reduced problem is
``K = (W H W)[rest, rest]``, ``ξ = (W Ξ)[rest]``, 2M − 2 dofs, an orthonormal basis of the
complement of the translations. Any further mode with ``λ ≤ zero_tol λ_max`` is counted
in ``n_extra_zero_modes`` and left out of the sums (it would signal an unstable packing).

From rest. Started at ``u = 0``, ``γ = 0`` at ``t = 0``, each mode adds the transient
``−(1/L²) γ0 c_k² ωζ/(λ_k²+ω²ζ²) e^{−λ_k t/ζ}`` to σ; measured over cycle n
(θ ∈ [2π(n−1), 2πn]) with ``b_k = λ_k/(ωζ)`` and ``D_k = e^{−2π(n−1) b_k}(1 − e^{−2π b_k})``::

    G'_n  = G' − (1/π) Σ_k w_k D_k / (1 + b_k²),   G''_n = G'' − (1/π) Σ_k w_k b_k D_k / (1 + b_k²)

with ``w_k`` the mode's term of G''. This is the exact continuous-time response the
dynamics must reproduce at γ0 → 0 (``linear_response_cycle3_from_rest`` of the reference).

Cost (2 CPU cores shared with other jobs, load 5–8, float64, after compilation; random
φ = 0.87 configurations with all particles kept). Hessian by 2N chunked Hessian-vector
products, O(N (N + P)); ``eigh`` of the (2N−2)² matrix, O(N³), dominates:
N = 256: 0.03 s + 0.1–1 s (load-dependent); N = 1000: 0.8 s + 2 s; N = 2000: 7 s + 19 s.
N = 4000 extrapolates to ~30 s + ~2.5 min with 0.5 GB per dense matrix (~2.5 GB peak):
still practical for a handful of samples; beyond N ≈ 5000 a sparse Hessian with
iterative solves is needed (not implemented). Compilation adds ~1–4 s per new (N, M, P).
See docs/linear-response.md.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import energy as E
from jamshear import pairs as P
from jamshear.checks import ParameterError, check_range, require_x64
from jamshear.space import MAX_ABS_STRAIN, to_fractional

Array = jnp.ndarray

ZERO_TOL = 1e-12  # modes with λ ≤ ZERO_TOL λ_max count as zero modes
HVP_CHUNK = 256  # Hessian columns per batch of Hessian-vector products (bounds memory)


class Modes(NamedTuple):
    """Non-zero-mode spectrum of one packing (rattlers, translations removed)."""

    G_aff: Array  # () affine modulus (1/L²)∂²U/∂γ² [k]
    eigenvalues: Array  # (2M−2,) λ_k of the reduced Hessian, ascending [k]
    coupling: Array  # (2M−2,) c_k = Ξ·e_k [k d0]
    L: Array  # () box side [d0]


class LinearResponse(NamedTuple):
    """Host-side summary of one packing (plain numpy / Python numbers)."""

    modes: Modes
    G_static: float  # G'(ω → 0) [k]
    lambda_min: float  # smallest non-zero eigenvalue [k]
    lambda_max: float  # [k]
    n_rattlers: int
    rattler_contacts: int  # overlapping contacts that touch a rattler (dropped)
    n_contacts: int  # contacts among non-rattlers
    n_extra_zero_modes: int  # modes with λ ≤ ZERO_TOL λ_max besides the translations
    max_force: float  # max |F| of the input [k d0]: the theory assumes equilibrium
    translation_residual: float  # max(|H t|, |Ξ·t|) before projection [k]


# ---------------------------------------------------------------- pure JAX part


def masked_pairs(pairs: P.PairList, diameters, rattler) -> P.PairList:
    """``pairs`` with contact distances from ``diameters`` (so that they can be
    differentiated) and every pair touching a ``rattler`` (N,) bool masked out."""
    dij = 0.5 * (diameters[pairs.i] + diameters[pairs.j])
    mask = pairs.mask & ~rattler[pairs.i] & ~rattler[pairs.j]
    return pairs._replace(dij=dij, mask=mask)


def lab_gradient(r, pairs: P.PairList, L, gamma=0.0, k=1.0):
    """``∂U/∂r`` (N, 2) at real positions ``r (N, 2)`` in the box ``B(γ)``: autodiff of
    ``energy(to_fractional(r, L, γ), …, γ)`` with respect to ``r`` [k d0]."""
    return jax.grad(lambda x: E.energy(to_fractional(x, L, gamma), pairs, L, gamma, k))(r)


def hessian_terms(r, pairs: P.PairList, L, gamma=0.0, k=1.0, chunk: int = HVP_CHUNK):
    """``(H (2N, 2N), Ξ (2N,), ∂²U/∂γ² ())`` at real positions ``r (N, 2)``, strain γ.

    ``H = ∂(∂U/∂r)/∂r`` at fixed γ; ``Ξ = ∂(∂U/∂r)/∂γ`` along the affine shear
    ``r = B(γ) s`` at fixed ``s`` (= −∂F/∂γ, what the overdamped dynamics feels);
    ``∂²U/∂γ²`` at fixed ``s``. (The stress-side mixed derivative ``∂(L²σ)/∂r`` differs
    from this Ξ by a term ∝ the forces: the two agree at mechanical equilibrium, where
    the linear-response formulae hold.) ``H`` is built from Hessian-vector products,
    ``chunk`` columns at a time, so memory stays O(chunk · P + N²).
    """
    n2 = r.size
    x0 = r.reshape(-1)
    s = to_fractional(r, L, gamma)
    zero = jnp.zeros((), r.dtype)

    def grad_flat(x, dg):
        from jamshear.space import to_real

        rr = to_real(s, L, gamma + dg) + (x - x0).reshape(r.shape)
        return lab_gradient(rr, pairs, L, gamma + dg, k).reshape(-1)

    def column(i):
        e = jnp.zeros(n2, r.dtype).at[i].set(1.0)
        return jax.jvp(lambda x: grad_flat(x, zero), (x0,), (e,))[1]

    H = jax.lax.map(column, jnp.arange(n2), batch_size=min(chunk, n2))
    H = 0.5 * (H + H.T)
    _, Xi = jax.jvp(lambda dg: grad_flat(x0, dg), (zero,), (jnp.ones((), r.dtype),))
    d2g = jax.grad(jax.grad(lambda dg: E.energy(s, pairs, L, gamma + dg, k)))(zero)
    return H, Xi, d2g


def _householder(m: int, dtype):
    """Unit ``w`` (m,) with ``(I − 2wwᵀ) e_0 = (1, …, 1)/√m``."""
    t = jnp.full((m,), 1.0 / np.sqrt(m), dtype)
    v = jnp.zeros((m,), dtype).at[0].set(1.0) - t
    return v / jnp.linalg.norm(v)


def reduce(H, Xi, keep):
    """Drop rattler dofs and project out the two translations (module docstring).

    Args:
      H: (2N, 2N) Hessian; Xi: (2N,); keep: (M,) int indices of the non-rattlers.
    Returns:
      ``(K (2M−2, 2M−2), ξ (2M−2,), residual ())`` with ``residual = max(|H t|, |Ξ·t|)``.
    """
    m = keep.shape[0]
    idx = jnp.concatenate([2 * keep, 2 * keep + 1])  # x block, then y block
    A = H[idx][:, idx]
    x = Xi[idx]
    w = _householder(m, H.dtype)
    z = jnp.zeros_like(w)
    V = jnp.stack([jnp.concatenate([w, z]), jnp.concatenate([z, w])], axis=1)  # (2M, 2)
    AV = A @ V
    WAW = A - 2 * V @ AV.T - 2 * AV @ V.T + 4 * V @ (V.T @ AV) @ V.T
    Wx = x - 2 * V @ (V.T @ x)
    rest = np.setdiff1d(np.arange(2 * m), [0, m])
    one = jnp.full_like(w, 1.0 / np.sqrt(m))
    T = jnp.stack([jnp.concatenate([one, z]), jnp.concatenate([z, one])])  # (2, 2M)
    residual = jnp.maximum(jnp.max(jnp.abs(A @ T.T)), jnp.max(jnp.abs(T @ x)))
    K = WAW[rest][:, rest]
    return 0.5 * (K + K.T), Wx[rest], residual


def modes(s, diameters, pairs: P.PairList, L, rattler, keep, gamma=0.0, k=1.0) -> Modes:
    """Spectrum of one packing: fractional ``s (N, 2)``, ``diameters (N,)``, ``rattler
    (N,)`` bool and ``keep (M,)`` = indices of ``~rattler`` (static length). Pure JAX."""
    return _spectrum(s, diameters, pairs, L, rattler, keep, gamma, k)[0]


def _spectrum(s, diameters, pairs, L, rattler, keep, gamma, k):
    K, xi, d2g, res = _reduced(s, diameters, pairs, L, rattler, keep, gamma, k)
    lam, vec = jnp.linalg.eigh(K)
    return Modes(d2g / L**2, lam, vec.T @ xi, jnp.asarray(L, s.dtype)), res


def _reduced(s, diameters, pairs, L, rattler, keep, gamma, k):
    from jamshear.space import to_real

    pl = masked_pairs(pairs, diameters, rattler)
    H, Xi, d2g = hessian_terms(to_real(s, L, gamma), pl, L, gamma, k)
    K, xi, res = reduce(H, Xi, keep)
    return K, xi, d2g, res


def static_modulus(s, diameters, pairs: P.PairList, L, rattler, keep, gamma=0.0, k=1.0):
    """``G_static = G_aff − (1/L²) ξᵀ K⁻¹ ξ`` by a linear solve (no eigenvectors, so it is
    smoothly differentiable in ``k``, ``diameters``, ``s``, ``L``). Scalar [k]."""
    K, xi, d2g, _ = _reduced(s, diameters, pairs, L, rattler, keep, gamma, k)
    return (d2g - xi @ jnp.linalg.solve(K, xi)) / L**2


def _nonzero(m: Modes, zero_tol=ZERO_TOL):
    return m.eigenvalues > zero_tol * jnp.max(m.eigenvalues)


def complex_modulus(m: Modes, omega, zeta=1.0, zero_tol=ZERO_TOL):
    """Steady ``(G'(ω), G''(ω))`` for ``omega (W,)`` from the modes (equations above)."""
    lam, c2, nz = m.eigenvalues, m.coupling**2, _nonzero(m, zero_tol)
    wz = jnp.asarray(omega)[..., None] * zeta
    den = lam**2 + wz**2
    gs = m.G_aff - jnp.sum(jnp.where(nz, c2 * lam / den, 0.0), axis=-1) / m.L**2
    gl = jnp.sum(jnp.where(nz, c2 * wz / den, 0.0), axis=-1) / m.L**2
    return gs, gl


def complex_modulus_from_rest(m: Modes, omega, zeta=1.0, cycle: int = 3, zero_tol=ZERO_TOL):
    """``(G'_n, G''_n)`` over cycle ``n`` of the response started at rest (docstring)."""
    lam, c2, nz = m.eigenvalues, m.coupling**2, _nonzero(m, zero_tol)
    wz = jnp.asarray(omega)[..., None] * zeta
    den = lam**2 + wz**2
    gs = m.G_aff - jnp.sum(jnp.where(nz, c2 * lam / den, 0.0), axis=-1) / m.L**2
    w = jnp.where(nz, c2 * wz / den, 0.0) / m.L**2
    b = lam / wz
    D = jnp.exp(-2 * np.pi * (cycle - 1) * b) * -jnp.expm1(-2 * np.pi * b)
    tr = jnp.where(nz, w * D / (1 + b**2), 0.0)
    return gs - jnp.sum(tr, -1) / np.pi, jnp.sum(w, -1) - jnp.sum(b * tr, -1) / np.pi


def static_from_modes(m: Modes, zero_tol=ZERO_TOL):
    """``G_static = G_aff − (1/L²) Σ_k c_k²/λ_k`` over non-zero modes. Scalar."""
    nz = _nonzero(m, zero_tol)
    lam = jnp.where(nz, m.eigenvalues, 1.0)
    return m.G_aff - jnp.sum(jnp.where(nz, m.coupling**2 / lam, 0.0)) / m.L**2


_spectrum_jit = jax.jit(_spectrum)


# ---------------------------------------------------------------- host wrappers


def prepare_pairs(s, diameters, L, gamma=0.0):
    """Pair list covering every possible contact (``r_list = 1.01 max d``), rattler mask
    ``(N,)`` bool and ``keep`` indices. Host helper (dynamic sizes)."""
    s = jnp.asarray(s)
    r_list = 1.01 * float(np.max(diameters))
    cap = P.suggest_capacity(P.count_candidates(s, L, gamma, r_list))
    pl = P.build(s, jnp.asarray(diameters), L, gamma, r_list, cap)
    contact = E.contact_mask(s, pl, L, gamma)
    ratt = np.asarray(E.rattlers(contact, pl, s.shape[0]))
    return pl, contact, ratt, np.flatnonzero(~ratt).astype(np.int32)


def linear_response(positions, diameters, L, k=1.0, gamma=0.0, zero_tol=ZERO_TOL):
    """Linear response of one packing given *real* positions ``(N, 2)`` at strain γ
    (default 0), ``diameters (N,)``, box side ``L`` and spring constant ``k``.

    Returns a :class:`LinearResponse`; feed ``.modes`` to :func:`complex_modulus`.
    """
    require_x64()
    positions = np.asarray(positions, np.float64)
    diameters = np.asarray(diameters, np.float64)
    n = diameters.shape[0]
    if positions.shape != (n, 2):
        raise ParameterError(f"positions has shape {positions.shape}, expected ({n}, 2)")
    L = check_range("L", L, 0.0, None, lo_open=True)
    k = check_range("k", k, 0.0, None, lo_open=True)
    gamma = check_range("gamma", gamma, -MAX_ABS_STRAIN, MAX_ABS_STRAIN)
    if not np.all(np.isfinite(positions)) or not np.all(diameters > 0):
        raise ParameterError("positions must be finite and diameters > 0")
    s = to_fractional(jnp.asarray(positions), L, gamma)
    pl, contact, ratt, keep = prepare_pairs(s, diameters, L, gamma)
    if keep.size < 2:
        raise ParameterError(f"only {keep.size} non-rattler particles: no rigid network")
    m, res = _spectrum_jit(s, jnp.asarray(diameters), pl, L, jnp.asarray(ratt),
                           jnp.asarray(keep), gamma, k)
    m = Modes(*(np.asarray(a) for a in m))
    lam = m.eigenvalues
    nz = np.asarray(_nonzero(m, zero_tol))
    con = np.asarray(contact)
    ri, rj = np.asarray(pl.i), np.asarray(pl.j)
    touch = con & (ratt[ri] | ratt[rj])
    fmax = float(np.max(np.abs(np.asarray(E.forces(s, pl, L, gamma, k)))))
    return LinearResponse(
        modes=m,
        G_static=float(static_from_modes(m, zero_tol)),
        lambda_min=float(lam[nz][0]) if nz.any() else float("nan"),
        lambda_max=float(lam[-1]),
        n_rattlers=int(ratt.sum()),
        rattler_contacts=int(touch.sum()),
        n_contacts=int((con & ~touch).sum()),
        n_extra_zero_modes=int((~nz).sum()),
        max_force=fmax,
        translation_residual=float(res),
    )


def summary(lr: LinearResponse, omega, zeta=1.0, cycle: int = 3) -> dict:
    """JSON-ready dict of one packing's linear response at frequencies ``omega``."""
    omega = [check_range("omega", w, 0.0, None, lo_open=True) for w in omega]
    zeta = check_range("zeta", zeta, 0.0, None, lo_open=True)
    cycle = check_range("cycle", cycle, 1, None, integer=True)
    gs, gl = (np.asarray(a) for a in complex_modulus(lr.modes, jnp.asarray(omega), zeta))
    rs, rl = (np.asarray(a) for a in
              complex_modulus_from_rest(lr.modes, jnp.asarray(omega), zeta, cycle))
    return {
        "G_aff": float(lr.modes.G_aff), "G_static": lr.G_static, "omega": omega,
        "G_storage": gs.tolist(), "G_loss": gl.tolist(),
        "from_rest_cycle": cycle, "G_storage_from_rest": rs.tolist(),
        "G_loss_from_rest": rl.tolist(),
        "lambda_min": lr.lambda_min, "lambda_max": lr.lambda_max,
        "n_rattlers": lr.n_rattlers, "rattler_contacts": lr.rattler_contacts,
        "n_contacts": lr.n_contacts, "n_modes": int(lr.modes.eigenvalues.size),
        "n_extra_zero_modes": lr.n_extra_zero_modes, "max_force": lr.max_force,
        "translation_residual": lr.translation_residual, "zeta": zeta,
    }


def packings_summary(packings, omega, k=1.0, zeta=1.0, cycle: int = 3, samples=None) -> list:
    """:func:`summary` of every selected sample of a :class:`jamshear.io.Packings`
    (a Python loop: samples differ in pair count and rattlers, hence in shapes)."""
    idx = list(range(packings.n_samples)) if samples is None else list(samples)
    for i in idx:
        if not 0 <= i < packings.n_samples:
            raise ParameterError(f"sample index {i} is outside [0, {packings.n_samples - 1}]")
    rows = []
    for i in idx:
        lr = linear_response(packings.positions[i], packings.diameters[i],
                             packings.box_size[i], k=k)
        row = {"sample": int(i), "N": int(packings.n_particles),
               "L": float(packings.box_size[i]), "phi": float(packings.phi[i]), "k": float(k)}
        row.update(summary(lr, omega, zeta=zeta, cycle=cycle))
        rows.append(row)
    return rows


def complex_modulus_batch(packings, omega, k=1.0, zeta=1.0):
    """Steady ``(G' (S, W), G'' (S, W))`` of every sample of a
    :class:`jamshear.io.Packings` at frequencies ``omega (W,)`` (numpy arrays)."""
    rows = packings_summary(packings, omega, k=k, zeta=zeta)
    return (np.array([r["G_storage"] for r in rows]), np.array([r["G_loss"] for r in rows]))
