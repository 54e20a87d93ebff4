"""Adaptive second-order Runge–Kutta–Chebyshev (RKC2) stepper for the overdamped model
(docs/model.md §2, §13; docs/integrators.md).

The equation is the fractional-coordinate gradient flow of :mod:`overdamped`,

    ds/dt = f(t, s) = B(γ(t))⁻¹ F(B(γ(t)) s) / ζ,     γ(t) = γ0 sin ωt,

integrated with RKC2 (Sommeijer, Shampine & Verwer 1997), damping ε = 2/13, s stages:

    Y0 = y_n,  Y1 = Y0 + μ̃1 h f(t_n, Y0),
    Yj = (1−μj−νj) Y0 + μj Y_{j−1} + νj Y_{j−2} + μ̃j h f(t_n + c_{j−1} h, Y_{j−1})
         + γ̃j h f(t_n, Y0),   j = 2..s,      y_{n+1} = Ys,

with the coefficients of docs/model.md §13 (:func:`coefficients`, tabulated once on the
host for s = 2..``s_max``). The step is stable for ``h ρ ≤ β(s) ≈ 0.65 s²`` where ρ bounds
the spectral radius of ∂f/∂y (that of the Hessian over ζ: ``B⁻¹ H B / ζ`` is similar to
``H / ζ``); each step takes ``s = 1 + ⌊√(1 + 1.54 h ρ)⌋`` stages (≥ 2).

Error control: the embedded estimate ``e = L (12 (y_n − y_{n+1}) + 6 h (f_n + f_{n+1}))/15``
(positions in d0), its RMS over the 2N coordinates against ``atol``; accept when
``‖e‖ ≤ atol``, next ``h = h · clip(0.8 (atol/‖e‖)^{1/3}, 0.1, 10)`` (limited after an
accepted step by the predictive controller of rkc.f, and to no growth right after a
rejection: Hairer & Wanner's facmax = 1; a regrown step mostly hit the same contact
change again, and this cut the rejections at ω = 1e-4 by a third), bounded above by
``h_max = T / MIN_STEPS_PER_CYCLE`` (T = 2π/ω) and by the stage cap (``h ≤ ((s_max−1)² − 1)
/ (1.54 ρ)``, so ``s ≤ s_max``: the fall-back of a stiff state is a smaller step, never an
unstable one). ``f_{n+1}`` is the next step's ``f_n`` (FSAL: s force evaluations per
accepted step). Steps are clipped to end exactly on the chunk ends of the run (phase
targets: cycle ends, record phases), so stroboscopic positions are exact.

Stage fitting: the stage count is an integer rounded up from the stability need, so a
proposed step a little longer than the longest of ``s − 1`` stages pays a whole stage
for that little; it is shortened to that length when this costs less per unit time,
``(s − 1 + c)/h_lo ≤ (s + c)/h`` with ``c`` = :data:`STEP_COST` the step's own work in
evaluations (:func:`fit_stages`; not a step cut at a predicted contact change, a retry
after a rejection, or the last steps of a chunk).

The stiffness bound ρ. ``ρ = 1.1 λ`` (Sommeijer et al.'s code takes 1.2; the stages
grow as √ρ, and 1.1 saved 2.4 % of the evaluations at ω = 1e-4), with
λ the largest Hessian eigenvalue from a power iteration on finite differences of the
force (``‖F(r + η v) − F(r)‖ / (η ‖v‖ ζ)``, the force is piecewise linear in r, so the
difference is the Hessian times v up to the contacts a 1e-7 d0 move toggles): 200
iterations at the start, then ``RHO_ITERS`` = 3 warm-started ones after every list
rebuild and every ``RHO_EVERY`` accepted steps (the contact network, hence λ, changes
slowly between them, so the warm vector is nearly converged: 3 instead of 10 took
2.6–5.7 % fewer evaluations at ω = 1e-4 and 1e-5, the moduli's errors equal within
2.5 %). The guard for the case the estimate is too small: an unstable mode grows
geometrically and enters the error estimate, the step is rejected, and the power
iteration is restarted from the error vector itself (dominated by the unstable mode) for
``RHO_ITERS_GUARD`` = 10 iterations, with ρ allowed only to grow. A step across a
contact change (where f has a kink and the step's error grows as h², not h³) is the
usual cause of a large rejected error here (99 % of the rejections at ω = 1e-4 had a
contact toggle inside the step): such a step
triggers the guard only when the step before it was rejected too, and its first retry
is shortened to end inside the bracket of stage times where the stages first saw the
toggle (at 0.1 h at least; the kink lock, :data:`KINK_LOCK`: the kink then lies near an
end of the step, where its error vanishes). Most contact changes are not met that way
but foreseen: each step ends just past (×1.02) the first sign change of a pair overlap
``d_ij − r`` predicted from its secant over the last accepted step (:func:`next_toggle`;
the overlaps come with the force evaluation) when that comes before the proposed step's
end (and after 0.1 of it; a nearer one, a grazing pair, turns the prediction off for
that step). tests/test_rkc.py checks ρ against the dense Hessian's spectrum, and
that a run whose ρ is deliberately made 5× too small still ends within tolerance.

Pair list: a step starts with a list valid to half the skin (rebuilt otherwise, with
the shear-aware test of :func:`jamshear.pairs.needs_rebuild`); every stage state
``Y_j`` is checked against the full skin, and a step that left it is rejected and
halved, so every force evaluation sees every pair within its contact distance.

Schedule: the engine's stepper (:func:`shared`) takes ``(n_step, Δt_eff, atol)`` as a
traced argument ``sched`` of ``init`` and ``advance`` (:func:`schedule_values`), so one
compiled program serves every ω and tolerance of a list size; :func:`rkc` given numbers
compiles them in (tests, benchmarks). The two take the same steps; their states agree to
rounding (XLA turns a division by a constant into a product with its reciprocal).

Branches: the list rebuild is not a per-step branch but the body of an outer loop, whose
inner loop runs the steps up to the next step that ends beyond half the skin (the
steps then carry the list unchanged; as a per-step branch its outputs, the list, the
evaluation and the per-pair sums, were copied at every step: 3 % of the wall time at
N = 1000, ω = 1e-4, the same bits). The per-step branches (ρ probe, measured-cycle sums)
take and return only the arrays they change; the accepted step's stress sums, state and FSAL
evaluation are computed every step and kept with a select (they are small), rather than
an accept/reject branch carrying the whole state (suspected of copying it; measured, the
two forms cost the same within the noise of a loaded machine). A stage's scalars
(coefficients × h, its strain) pass through ``jax.lax.optimization_barrier``: fused into
the (N, 2) update, their dynamic slices of the coefficient table were recomputed per
element (docs/integrators.md, "Cost of a stage").

Observables on variable steps (per accepted step from ``t_a`` to ``t_b``; docs/integrators.md):

* σ harmonics ``∫σ sin kθ dθ``, ``∫σ cos kθ dθ``, per-pair stress, Fourier sums of the
  non-affine trajectory ``∫ (r̃ − r̃_0) {1, sin kθ, cos kθ} dθ``, work
  ``W = ∫ σ L² γ̇ dt`` and dissipation ``D = ∫ |F|²/ζ dt``: the three-point rule of
  :func:`three_point` over the previous accepted point and the step's ends, with the
  exact phase of each (third order on unequal steps, where the trapezoid is second
  order; on equal steps its sum over a cycle is the trapezoid's, spectrally accurate);
  the first step of a chunk is a trapezoid. The sums carry the weight ``h / Δt_eff``
  per unit so that :func:`jamshear.analysis.moduli.harmonics_from_sums` with ``n_step``
  grid points gives the integrals. ``W − D = ΔU`` holds to the quadrature error. The
  measured cycle's (N, 2)- and (P,)-sized sums (trajectory, per-pair stress) add each
  accepted point once, with the weight it gathers over the three steps that use it
  (``α_b`` of the step it ends, ``α_a`` of the next, ``α_p`` of the one after; a chunk's
  last two points at its end): one update per step instead of three, the same sums up
  to rounding (3 % less time per measured step at N = 1000, ω = 1e-5).
* N_cc: the contact state is read at *every stage* ``Y_0 … Y_s`` (the force evaluation
  returns it for free), and the toggles along that chain of an accepted step are
  committed; a contact that opens and closes between two stages of one step is lost,
  as it is between two Euler steps.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import accumulate as A
from jamshear import energy as E
from jamshear import pairs as P
from jamshear.dynamics.overdamped import ListParams, System, as_step, initial_list
from jamshear.protocol import phase, strain

Array = jnp.ndarray

EPS = 2.0 / 13.0  # damping of the Chebyshev stability polynomial
S_MAX = 160  # static stage cap
MIN_STEPS_PER_CYCLE = 2000  # h ≤ T / 2000
RHO_SAFETY = 1.1
RHO_EVERY = 25  # accepted steps between warm power iterations
RHO_ITERS = 3  # warm iterations of a routine probe (rebuilds, every RHO_EVERY steps)
RHO_ITERS_GUARD = 10  # iterations restarted from the error vector after a guarded rejection
RHO_ITERS_COLD = 200
ETA = 1e-7  # RMS size of the finite-difference probe [d0]
H_MIN = 1e-9  # a step below this [τ0] is a fault (reported as non-finite)
FAC_MIN, FAC_MAX, FAC_SAFETY = 0.1, 10.0, 0.8
# A first rejection across a contact change is retried with the step ending inside the
# bracket of stage times (c_{k−1} h, c_k h) where the first toggle was seen, at this
# fraction of it (None: off; docs/integrators.md, "RKC2 as implemented")
KINK_LOCK = 0.2
# A step ends just past the first contact change predicted from the overlaps' secant
# (:func:`next_toggle`), at (1 + PREDICT_PAD) of its time, unless that is nearer than
# PREDICT_MIN of the proposed step (grazing pairs; docs/integrators.md)
PREDICT_MIN, PREDICT_PAD = 0.1, 0.02
# a step's own work beyond its force evaluations, in evaluations (rebuild test, error,
# controller, quadrature, selects: 23–38 µs a step against ~32 µs an evaluation at
# N = 1000, one core; benchmarks/bench_rkc_step_overhead.py), for :func:`fit_stages`
STEP_COST = 0.8
STAGE_PAIRS = True  # two stages per loop iteration (no rotating carry: fewer copies)
GUARD_RATIO = 4.0  # rejected error / atol above which ρ is re-estimated from the error
# the measured cycle's sums (updated in a branch of their own: most cycles skip them):
# the fields of the positions, contacts and pair-stress accumulators, less r̃_start
MEASURED = tuple(f for a in (A.POSITIONS, A.CONTACTS, A.PAIR_STRESS) for f in a.fields
                 if f != "r_start")


def three_point(h, k, have_prev=True):
    """Weights ``(α_p, α_a, α_b)`` of the variable-step three-point rule

        ∫_{t_a}^{t_b} g dt ≈ h (α_p g(t_p) + α_a g(t_a) + α_b g(t_b)),
        α_p = −h² / (6k(h+k)),  α_a = (h+3k) / (6k),  α_b = (2h+3k) / (6(h+k)),

    the exact integral over the step ``h = t_b − t_a`` of the quadratic through the
    previous accepted point ``t_p = t_a − k`` and the step's ends (third order per
    cycle, where the trapezoid rule is second order on unequal steps). Equal steps give
    ``(−1, 8, 5)/12`` (Adams–Moulton), whose sum over a periodic grid is the trapezoid
    sum, so the spectral accuracy of equal steps is kept; ``k → ∞`` and ``have_prev``
    False give the trapezoid ``(0, ½, ½)``. Any broadcastable shapes."""
    k = jnp.where(have_prev, k, 1.0)
    ap = -h * h / (6.0 * k * (h + k))
    aa = (h + 3.0 * k) / (6.0 * k)
    ab = (2.0 * h + 3.0 * k) / (6.0 * (h + k))
    return (jnp.where(have_prev, ap, 0.0), jnp.where(have_prev, aa, 0.5),
            jnp.where(have_prev, ab, 0.5))


def coefficients(s: int, eps: float = EPS) -> np.ndarray:
    """RKC2 coefficients ``(μ, ν, μ̃, γ̃, c)`` for ``s`` stages, each ``(s + 1,)``
    (index j = 0..s; docs/model.md §13), computed in float64 by the Chebyshev recurrences
    ``T_j = 2 w0 T_{j−1} − T_{j−2}`` and their derivatives at ``w0 = 1 + ε/s²``."""
    w0 = 1.0 + eps / s**2
    T, dT, ddT = np.zeros(s + 1), np.zeros(s + 1), np.zeros(s + 1)
    T[0], T[1], dT[1] = 1.0, w0, 1.0
    for j in range(2, s + 1):
        T[j] = 2 * w0 * T[j - 1] - T[j - 2]
        dT[j] = 2 * w0 * dT[j - 1] + 2 * T[j - 1] - dT[j - 2]
        ddT[j] = 2 * w0 * ddT[j - 1] + 4 * dT[j - 1] - ddT[j - 2]
    w1 = dT[s] / ddT[s]
    b = np.zeros(s + 1)
    b[2:] = ddT[2:] / dT[2:] ** 2
    b[0] = b[1] = b[2]
    a = 1.0 - b * T
    mu, nu, mut, gt, c = (np.zeros(s + 1) for _ in range(5))
    mut[1] = b[1] * w1
    for j in range(2, s + 1):
        mu[j] = 2 * w0 * b[j] / b[j - 1]
        nu[j] = -b[j] / b[j - 2]
        mut[j] = 2 * w1 * b[j] / b[j - 1]
        gt[j] = -a[j - 1] * mut[j]
        c[j] = w1 * ddT[j] / dT[j]
    c[1] = c[2] / dT[2]
    return np.stack([mu, nu, mut, gt, c])


def coefficient_table(s_max: int = S_MAX) -> np.ndarray:
    """``(5, s_max + 1, s_max + 1)``: ``table[:, s, j]`` = :func:`coefficients` (s)[:, j]."""
    tab = np.zeros((5, s_max + 1, s_max + 1))
    for s in range(2, s_max + 1):
        tab[:, s, : s + 1] = coefficients(s)
    return tab


def stage_scalars(co, j, h, gamma):
    """Stage ``j``'s scalars ``(1 − μj − νj, μj, νj, μ̃j h, γ̃j h, γ)`` (``co``: the
    ``(5, s_max + 1)`` coefficients of the step's stage count), materialised by an
    optimisation barrier: fused into the (N, 2) update, their dynamic slices of the
    table were recomputed per element (10 % of a stage at N = 1000)."""
    return jax.lax.optimization_barrier(jnp.stack(
        [1.0 - co[0, j] - co[1, j], co[0, j], co[1, j], co[2, j] * h, co[3, j] * h, gamma]))


def stage_update(cj, y0, ym1, ym2, fm1, f0):
    """``Yj = (1−μj−νj) Y0 + μj Y_{j−1} + νj Y_{j−2} + μ̃j h f(Y_{j−1}) + γ̃j h f(Y0)``
    from :func:`stage_scalars` ``cj``; arrays ``(N, 2)``."""
    return cj[0] * y0 + cj[1] * ym1 + cj[2] * ym2 + cj[3] * fm1 + cj[4] * f0


def stages_for(h, rho):
    """``s = 1 + ⌊√(1 + 1.54 h ρ)⌋`` (≥ 2)."""
    return jnp.maximum(2, 1 + jnp.floor(jnp.sqrt(1.0 + 1.54 * h * rho)).astype(jnp.int32))


def fit_stages(h, rho, step_cost=STEP_COST):
    """The proposed step ``h`` [τ0], or the longest step of one stage fewer when that
    costs less per unit time. With ``s`` = :func:`stages_for` ``(h, ρ)`` stages, the
    longest step of ``s − 1`` stages is ``h_lo = ((s−1)² − 1)/(1.54 ρ)`` (just below it);
    it is taken when ``(s − 1 + c)/h_lo ≤ (s + c)/h`` with ``c`` = ``step_cost`` (a
    step's own work in force evaluations), i.e. when ``h`` lies in the lower part of its
    stage band, where the stage count was rounded up the most. Never longer than ``h``,
    never more stages; any broadcastable shapes."""
    s = stages_for(h, rho)
    h_lo = ((s - 1) ** 2 - 1) / (1.54 * rho) * (1.0 - 1e-9)  # stages_for(h_lo) = s − 1
    fit = (s > 2) & (h_lo * (s + step_cost) >= h * (s - 1 + step_cost))
    return jnp.where(fit, h_lo, h)


class RKCState(NamedTuple):
    s: Array  # (B, N, 2) fractional coordinates, unwrapped
    pairs: P.PairList
    step: Array  # () int64: grid position (chunk ends are multiples of Δt_eff)
    h: Array  # (B,) proposed next step [τ0]
    rho: Array  # (B,) stiffness bound ρ ≥ λ_max/ζ [1/τ0]
    v: Array  # (B, N, 2) power-iteration vector (lab frame)
    since: Array  # (B,) int32 accepted steps since the last ρ estimate
    nfev: Array  # (B,) int64 force evaluations (stages, probes of ρ included)
    accepted: Array  # (B,) int64
    rejected: Array  # (B,) int64
    max_stages: Array  # (B,) int32


class Eval(NamedTuple):
    """One force evaluation of one sample at fractional positions ``s (N, 2)``."""

    fz: Array  # (N,) complex lab-frame force F_x + i F_y [k d0]
    v: Array  # (N, 2) ds/dt = B⁻¹F/ζ
    sigma: Array  # () shear stress [k]
    contact: Array  # (P,) bool
    psig: Array  # (P,) per-pair stress [k]
    f2: Array  # () Σ|F_i|² [k² d0²]
    gamma: Array  # () strain
    delta: Array  # (P,) overlaps d_ij − r [d0] (contact changes are its sign changes)


class Stepper(NamedTuple):
    init: object  # (s0, system, step=0, sched=None) -> RKCState
    advance: object  # (state1, acc1, system1, nsteps, measure, atol_=None, sched=None)
    #                  -> (state1, acc1, fault)
    # the run's (n_step, Δt_eff, atol) for :func:`shared` steppers, which take it as data
    schedule: tuple | None = None


# the fields of one record of a step log (``rkc(..., log=...)``, :class:`StepLog`)
STEP_LOG_FIELDS = (
    "t",  # time of the step's start since the run's start [τ0]
    "h",  # step taken [τ0]
    "stages",  # s (force evaluations of the step)
    "err",  # error norm / atol (≤ 1: accepted)
    "accepted",  # 1 accepted, 0 rejected
    "cut",  # ended at a predicted contact change (next_toggle)
    "retry",  # the step before it was rejected
    "toggles",  # pair contact toggles seen along the step's stages
    "clipped",  # shortened to end on (or halve the way to) the chunk's end
    "h_proposed",  # the controller's step before the stage cap, cut and clip [τ0]
    "rho",  # stiffness bound ρ [1/τ0]
    "probe",  # power iterations of ρ after the step (force evaluations)
    "rebuild",  # the accepted step ends beyond half the skin (a list rebuild follows)
)


class StepLog:
    """Host-side collector of an RKC step log: pass it as ``rkc(..., log=StepLog())``
    and read :meth:`table` after the chunks have run (``block_until_ready``). The
    records arrive from a host callback, sorted here by their time and acceptance (a
    rejected step and its retry share their start)."""

    def __init__(self):
        self.records = []

    def __call__(self, rec):
        self.records.append(np.asarray(rec, np.float64))

    def table(self) -> dict:
        """``{field: (n_steps,) array}`` of :data:`STEP_LOG_FIELDS`, in step order."""
        if not self.records:
            return {f: np.zeros(0) for f in STEP_LOG_FIELDS}
        a = np.stack(self.records)
        i = STEP_LOG_FIELDS.index
        order = np.lexsort((a[:, i("accepted")], a[:, i("t")]))
        return {f: a[order, k] for k, f in enumerate(STEP_LOG_FIELDS)}


def schedule_values(static, sched, atol_=None):
    """``(n_step, Δt_eff, atol, ω, h_max)`` of a step loop: from ``sched`` (a traced
    ``(3,)`` array ``[n_step, Δt_eff, atol]``: the program does not depend on the
    schedule, so one compilation serves every ω and tolerance) or else the stepper's
    own ``static`` ``(n_step, Δt_eff, atol)`` (Python numbers, constants of the
    program); ``atol_`` overrides the tolerance. ``ω = 2π/(n_step Δt_eff)``, ``h_max =
    n_step Δt_eff / MIN_STEPS_PER_CYCLE``."""
    n_step, dt_eff, atol = static if sched is None else (sched[0], sched[1], sched[2])
    if n_step is None:
        raise ValueError("this RKC stepper takes its schedule as data: pass sched="
                         "[n_step, dt_eff, atol] (see rkc.shared)")
    period = n_step * dt_eff
    omega = 2.0 * np.pi / period
    return (n_step, dt_eff, atol if atol_ is None else atol_, omega,
            period / MIN_STEPS_PER_CYCLE)


def evaluate(s, pairs, sys1: System, gamma) -> Eval:
    """Bare force evaluation (the stage of RKC): the fast pair pass of one sample,
    :func:`jamshear.energy.pair_pass_overlaps` (with the pairs' overlaps)."""
    fz, sigma, contact, psig, delta = E.pair_pass_overlaps(s, pairs, sys1.L, gamma, sys1.k)
    fx, fy = fz.real, fz.imag
    inv = 1.0 / (sys1.zeta * sys1.L)
    v = jnp.stack([inv * (fx - gamma * fy), inv * fy], axis=-1)
    return Eval(fz, v, sigma, contact, psig, jnp.sum(fx * fx + fy * fy), gamma, delta)


def power_lambda(s, pairs, sys1: System, gamma, fz0, v, iters):
    """Largest Hessian eigenvalue over ζ by ``iters`` (an int, or a traced one) power
    iterations on finite differences of the force around ``s`` (lab-frame vector
    ``v (N, 2)``, warm start). Returns ``(λ/ζ, v)``; one force evaluation per iteration."""
    L = sys1.L

    def body(_, carry):
        v, _lam = carry
        v = v - jnp.mean(v, axis=0)  # no rigid translation (a zero mode)
        v = v / jnp.maximum(jnp.sqrt(jnp.mean(v * v)), 1e-300)
        dr = ETA * v
        ds = jnp.stack([(dr[:, 0] - gamma * dr[:, 1]) / L, dr[:, 1] / L], axis=-1)
        fz1, _, _, _ = E.pair_pass_complex(s + ds, pairs, L, gamma, sys1.k)
        dfz = fz1 - fz0
        df = jnp.stack([dfz.real, dfz.imag], axis=-1)
        lam = jnp.sqrt(jnp.mean(df * df)) / (ETA * sys1.zeta)
        return df, lam

    v, lam = jax.lax.fori_loop(0, iters, body, (v, jnp.zeros((), s.dtype)))
    return lam, v


def next_toggle(delta, delta_p, k, valid):
    """Time from now to the first contact change predicted from the overlaps ``δ (P,)``
    now and ``δ_p (P,)`` a time ``k`` earlier: the secant ``δ̇ ≈ (δ − δ_p)/k`` meets
    ``δ = 0`` after ``−δ/δ̇ = k δ/(δ_p − δ)`` where ``δ δ̇ < 0`` (a contact opening or a
    gap closing), for the pairs ``valid (P,)``. Returns ``()``: the smallest such time
    [τ0] (``inf`` when no pair approaches a change)."""
    d = delta_p - delta
    ok = valid & (delta * d > 0)
    m = jnp.min(jnp.where(ok, delta / jnp.where(ok, d, 1.0), jnp.inf))
    return jnp.where(m < jnp.inf, k * m, jnp.inf)  # no 0 · inf at a chunk start (k = 0)


def rkc(n_step: int | None, dt_eff: float | None, lp: ListParams, atol: float | None, *,
        s_max: int = S_MAX,
        rho_scale: float = 1.0, rho_guard: bool = True, stage_contacts: bool = True,
        kink_lock="default", predict: bool = True, stage_fit: bool = True,
        log=None):
    """The RKC2 stepper of the run engine.

    Args:
      n_step, dt_eff: the run's phase grid (chunk ends are multiples of ``dt_eff``;
        ``θ = 2π u / n_step`` at grid position ``u``).
      lp: pair-list parameters; atol: absolute tolerance on positions [d0].
        ``n_step``, ``dt_eff``, ``atol`` None: the schedule is data, given to every
        ``init`` and ``advance`` call as ``sched`` (:func:`shared`, :func:`schedule_values`).
      s_max: stage cap; rho_scale, rho_guard, stage_contacts: for tests only (a
        deliberately wrong ρ, the rejection guard off, N_cc from step ends only);
        kink_lock: where in the toggle's stage bracket a retried step ends
        (:data:`KINK_LOCK`; None: the elementary controller alone); predict: end steps
        at predicted contact changes (:data:`PREDICT_MIN`, :data:`PREDICT_PAD`);
        stage_fit: shorten a step to one stage fewer where that is cheaper per unit
        time (:func:`fit_stages`).
      log: None, or a host function called at every step (accepted or rejected) with
        one ``(len(STEP_LOG_FIELDS),)`` float64 record (:class:`StepLog` collects them;
        diagnostics of the controller, ``benchmarks/bench_rkc_step_log.py``). It adds
        a host callback per step and leaves the numbers unchanged; one sample.
    Returns:
      :class:`Stepper`: ``init(s0 (B, N, 2), system[, step, sched]) -> RKCState`` and the
      per-sample ``advance(state1, acc1, system1, nsteps, measure[, atol_, sched])`` (no
      batch axis) that moves one sample ``nsteps`` grid steps ahead in time
      (``nsteps Δt_eff``).
    """
    kink_lock = KINK_LOCK if kink_lock == "default" else kink_lock
    stage_pairs = STAGE_PAIRS
    tab = jnp.asarray(coefficient_table(s_max))
    static = (n_step, dt_eff, atol)
    cap_num = ((s_max - 1) ** 2 - 1) / 1.54

    def init(s0, system: System, step=0, sched=None):
        s0 = jnp.asarray(s0)
        step = as_step(step)
        # the list from the chunk-end observer's program, shared with Euler's init (one
        # build compiled for all three: overdamped.measure_state)
        pairs, gamma = initial_list(s0, system, step, schedule_values(static, sched)[0], lp)
        return init_rho(s0, pairs, system, step, gamma, sched)

    @jax.jit
    def init_rho(s0, pairs, system: System, step, gamma, sched):
        """The state at ``s0`` on ``pairs``: ρ from RHO_ITERS_COLD power iterations."""
        dt_eff, h_max = (schedule_values(static, sched)[i] for i in (1, 4))
        key = jax.random.PRNGKey(0)
        v0 = jax.random.normal(key, s0.shape[-2:], s0.dtype)

        def one(args):
            s1, pl, sys1, g = args
            ev = evaluate(s1, pl, sys1, g)
            lam, v = power_lambda(s1, pl, sys1, g, ev.fz, v0, RHO_ITERS_COLD)
            return lam, v

        lam, v = jax.lax.map(one, (s0, pairs, system, gamma))
        B = s0.shape[0]
        rho = jnp.maximum(RHO_SAFETY * rho_scale * lam, 1e-6)
        h = jnp.full((B,), jnp.minimum(dt_eff, h_max), s0.dtype)  # not weak-typed: the chunk
        # would compile again for its own output (h strongly typed) on the second call
        zi = jnp.zeros((B,), jnp.int64)
        return RKCState(s0, pairs, step, h, rho, v, jnp.zeros((B,), jnp.int32),
                        zi + RHO_ITERS_COLD + 1, zi, zi, jnp.zeros((B,), jnp.int32))

    def advance(st, acc, sys1: System, nsteps, measure, atol_=None, sched=None):
        """One sample (no batch axis): ``st`` fields without B, ``acc`` likewise.
        ``atol_`` (a traced scalar) overrides the stepper's ``atol``; ``sched`` (traced
        ``[n_step, Δt_eff, atol]``) replaces the stepper's schedule
        (:func:`schedule_values`)."""
        n_step, dt_eff, tol, omega, h_max = schedule_values(static, sched, atol_)
        # ``measure``: a Python bool (the measured sums compiled in or out) or a traced one
        static_m = isinstance(measure, bool)
        measures = not static_m or measure  # the program has the measured sums
        Kh = acc.sum_sin.shape[-1]
        # time τ since the chunk start as a (fractional) grid position u = u0 + τ/Δt_eff,
        # so phase and strain are jamshear.protocol's θ(u), γ(u); the chunk end is the
        # integer u0 + nsteps exactly (γ = 0 exactly at cycle ends, as for Euler)
        u0 = jnp.mod(st.step, n_step).astype(st.s.dtype)
        u_end = u0 + nsteps
        T = nsteps * dt_eff
        n = st.s.shape[-2]

        def u_at(tau):
            return u0 + tau / dt_eff

        def gamma_at(u):
            return strain(u, n_step, sys1.gamma0)

        class C(NamedTuple):
            st: RKCState  # s, pairs, h, ρ, v, counters of the sample
            tau: Array  # time since the chunk start
            ev: Eval  # the force evaluation at st.s, t = tau (FSAL)
            err_prev: Array  # error norm of the last accepted step (controller)
            h_prev: Array
            acc: A.Accumulators
            done: Array
            fault: Array
            rejected: Array  # the last step was rejected (no growth in the next one)
            # the previous accepted point t_p (quadrature, :func:`three_point`): its
            # stress, Σ|F|², per-pair stress (follows the pairs on rebuilds), positions
            sig_p: Array
            f2_p: Array
            psig_p: Array
            delta_p: Array  # overlaps there (the secant of the contact-change prediction)
            s_p: Array
            u_p: Array
            have_p: Array  # False at a chunk start: the first step is a trapezoid
            need: Array  # the list fails half the skin at st.s: rebuild before the next step
            pend_p: Array  # measured sums: the weight gathered so far by the point t_p
            pend_a: Array  # and by t_a (added once, when t_p's last step is taken)

        ev0 = evaluate(st.s, st.pairs, sys1, gamma_at(u0))
        c0 = C(st._replace(nfev=st.nfev + 1), jnp.zeros((), st.s.dtype), ev0,
               jnp.ones((), st.s.dtype), st.h, acc, jnp.asarray(nsteps <= 0),
               jnp.asarray(False), jnp.asarray(False), jnp.zeros_like(ev0.sigma),
               jnp.zeros_like(ev0.f2), jnp.zeros_like(ev0.psig),
               jnp.zeros_like(ev0.delta), st.s, u0, jnp.asarray(False),
               P.needs_rebuild(st.pairs, st.s, sys1.L, ev0.gamma, lp.r_cut, 0.5 * lp.skin),
               jnp.zeros((), st.s.dtype), jnp.zeros((), st.s.dtype))

        def cond(c):
            return ~(c.done | c.fault | c.st.pairs.overflow)

        def cond_steps(c):  # the steps between two rebuilds
            return cond(c) & ~c.need

        def error_vector(y0, ys, h, f0, fb):
            """The embedded estimate ``L (12 (y_n − y_{n+1}) + 6 h (f_n + f_{n+1}))/15`` of
            the step's local error [d0], ``(N, 2)``."""
            return sys1.L * (12.0 * (y0 - ys) + 6.0 * h * (f0 + fb)) / 15.0

        def add_point(a, s_pt, sin_k, cos_k, w, psig):
            """One accepted point's measured sums with weight ``w``: the trajectory at
            fractional positions ``s_pt (N, 2)`` and the per-pair stress ``psig (P,)``."""
            a = A.update_trajectory_weighted(a, sys1.L * s_pt, sin_k, cos_k, w)
            return A.update_pair_stress(a, w * psig, sin_k[0], cos_k[0])

        def rebuild(ops):
            """A list valid to half the skin at the step start (per-pair sums follow
            their pairs), the force evaluation redone with it; only what it changes goes
            through the branch."""
            s, pairs, ev, per = ops
            new = lp.build(s, sys1.diameters, sys1.L, ev.gamma)
            new = new._replace(overflow=new.overflow | pairs.overflow)
            per = tuple(P.carry_over(pairs, new, x, n, fill=jnp.zeros((), x.dtype))
                        for x in per)
            return new, evaluate(s, new, sys1, ev.gamma), per

        def probe(ops):
            """ρ from RHO_ITERS warm power iterations (seed ``v``); after a guarded
            rejection (``grow``: seed the error vector, formed here from the step's
            ``est`` operands, so the steps that do not probe skip that (N, 2) pass)
            RHO_ITERS_GUARD of them, and ρ may only grow."""
            s, pairs, gamma, fz, v, rho_old, grow, iters, est = ops
            v = jnp.where(grow, error_vector(*est), v)
            lam, v = power_lambda(s, pairs, sys1, gamma, fz, v, iters)
            rho = jnp.maximum(RHO_SAFETY * rho_scale * lam, 1e-6)
            return jnp.where(grow, jnp.maximum(rho, rho_old), rho), v

        def rebuild_then_steps(c):
            """The list rebuilt where a step ended beyond half the skin, then the steps
            up to the next such end (or the chunk's end): the steps' loop carries the
            list unchanged instead of taking it from a per-step branch (whose outputs
            XLA copied at every step: the list, the evaluation, the per-pair sums)."""
            st, need = c.st, c.need
            per = tuple(getattr(c.acc, f) for f in A.PER_PAIR) + (c.psig_p, c.delta_p)
            pairs, ev, per = jax.lax.cond(need, rebuild, lambda o: o[1:],
                                          (st.s, st.pairs, c.ev, per))
            per, psig_p, delta_p = per[:-2], per[-2], per[-1]
            st = st._replace(pairs=pairs, nfev=st.nfev + need.astype(st.nfev.dtype),
                             since=jnp.where(need, RHO_EVERY, st.since))
            acc = c.acc._replace(**dict(zip(A.PER_PAIR, per)))
            c = c._replace(st=st, ev=ev, acc=acc, psig_p=psig_p, delta_p=delta_p,
                           need=jnp.asarray(False))
            return jax.lax.while_loop(cond_steps, body, c)

        def body(c):
            st, ev, acc, psig_p, delta_p = c.st, c.ev, c.acc, c.psig_p, c.delta_p
            rem = T - c.tau
            u_a = u_at(c.tau)
            h1 = jnp.minimum(st.h, cap_num / st.rho)
            if predict:
                # end the step just past the first contact change predicted from the
                # overlaps' secant over the last accepted step, so that f's kink lies at
                # the step's end (where its error vanishes) instead of inside it (a
                # rejection, the kink lock's retry); a nearer one (a grazing pair) is
                # left to the kink lock
                t_tog = next_toggle(ev.delta, delta_p, (u_a - c.u_p) * dt_eff,
                                    st.pairs.mask & c.have_p)
                cut = (t_tog < h1) & (t_tog > PREDICT_MIN * h1)
                # (never longer than h1: the stage cap and h_max hold)
                h1 = jnp.where(cut, jnp.minimum((1.0 + PREDICT_PAD) * t_tog, h1), h1)
            last = h1 >= rem
            split = 2.0 * h1 >= rem  # (and not last) the chunk's end in two equal steps
            if stage_fit:
                # one stage fewer where that costs less per unit time (fit_stages); not
                # for a step cut at a predicted contact change (it keeps its end at the
                # change), a retry (it keeps the length its rejection chose: the kink
                # lock's bracket) or the chunk's last steps (decided on the unfitted
                # step, so that a fit never adds a step at the chunk's end)
                keep = c.rejected | (cut if predict else False)
                h1 = jnp.where(keep, h1, fit_stages(h1, st.rho))
            h = jnp.where(last, rem, jnp.where(split, 0.5 * rem, h1))
            tau_b = jnp.where(last, T, c.tau + h)
            u_b = jnp.where(last, u_end, u_at(c.tau + h))
            ns = jnp.minimum(stages_for(h, st.rho), s_max)
            co = tab[:, ns]  # (5, s_max + 1)
            y0, f0 = st.s, ev.v
            y1 = y0 + co[2, 1] * h * f0
            tog0 = jnp.zeros(ev.contact.shape, jnp.int32)

            none = jnp.asarray(s_max + 1, jnp.int32)

            def one_stage(j, ym1, ym2, prev, tog, bad, kf):
                """Stage j: Y_j from Y_{j−1}, Y_{j−2}; the contact state at Y_{j−1}."""
                cj = stage_scalars(co, j, h, gamma_at(u_at(c.tau + co[4, j - 1] * h)))
                g = cj[5]
                e = evaluate(ym1, st.pairs, sys1, g)
                if stage_contacts:
                    changed = e.contact != prev
                    tog = tog + changed.astype(jnp.int32)
                    kf = jnp.where((kf == none) & jnp.any(changed), j - 1, kf)
                    prev = e.contact
                bad = bad | P.needs_rebuild(st.pairs, ym1, sys1.L, g, lp.r_cut, lp.skin)
                return stage_update(cj, y0, ym1, ym2, e.v, f0), prev, tog, bad, kf

            if not stage_pairs:
                def stage(j, sc):
                    ym1, ym2, prev, tog, bad, kf = sc
                    y, prev, tog, bad, kf = one_stage(j, ym1, ym2, prev, tog, bad, kf)
                    return y, ym1, prev, tog, bad, kf

                ys, _, prev, tog, bad, kf = jax.lax.fori_loop(
                    2, ns + 1, stage, (y1, y0, ev.contact, tog0, jnp.asarray(False), none))
            else:
                # two stages per iteration: each writes the slot of the state it no longer
                # needs (Y_j over Y_{j−2}), so the loop carry never rotates, which cost
                # copies of the (N, 2) states and (P,) contacts at every stage
                def two(i, sc):
                    # Y_{j−1}, Y_{j−2}; contacts at Y_{j−2} (pa) and Y_{j−3} (pb, dead)
                    ya, yb, pa, pb, tog, bad, kf = sc
                    j = 2 + 2 * i
                    yb, pb, tog, bad, kf = one_stage(j, ya, yb, pa, tog, bad, kf)
                    ya, pa, tog, bad, kf = one_stage(j + 1, yb, ya, pb, tog, bad, kf)
                    return ya, yb, pa, pb, tog, bad, kf

                m = ns - 1  # stages j = 2..ns
                ya, yb, pa, pb, tog, bad, kf = jax.lax.fori_loop(
                    0, m // 2, two, (y1, y0, ev.contact, ev.contact, tog0,
                                     jnp.asarray(False), none))

                def final_stage(o):  # m odd: stage ns
                    ya, yb, pa, tog, bad, kf = o
                    y, p, tog, bad, kf = one_stage(ns, ya, yb, pa, tog, bad, kf)
                    return y, p, tog, bad, kf

                ys, prev, tog, bad, kf = jax.lax.cond(
                    m % 2 == 1, final_stage, lambda o: (o[0], o[2], o[3], o[4], o[5]),
                    (ya, yb, pa, tog, bad, kf))
            eb = evaluate(ys, st.pairs, sys1, gamma_at(u_b))
            changed = eb.contact != prev
            kf = jnp.where((kf == none) & jnp.any(changed), ns, kf)
            tog = tog + changed.astype(jnp.int32)
            drift_b = P.rebuild_drift(st.pairs, ys, sys1.L, eb.gamma, lp.r_cut)
            bad = bad | (drift_b >= lp.skin)
            evec = error_vector(y0, ys, h, f0, eb.v)
            err = jnp.sqrt(jnp.mean(evec * evec)) / tol  # ≤ 1: accept
            ok_num = jnp.isfinite(err)
            accept = (err <= 1.0) & ~bad & ok_num
            # elementary controller, limited by the predictive (Gustafsson) one after an
            # accepted step, as in Sommeijer et al.'s rkc.f
            e13 = jnp.maximum(err, 1e-10) ** (1.0 / 3.0)
            fac = FAC_SAFETY / e13
            pred = (h / c.h_prev) * (c.err_prev / jnp.maximum(err, 1e-10)) ** (1.0 / 3.0)
            fac = jnp.where(accept & (st.accepted > 0), fac * jnp.minimum(1.0, pred), fac)
            # no growth right after a rejection (facmax = 1, Hairer & Wanner II.4): the
            # rejections here are mostly steps across a contact change (a kink of f),
            # and a regrown step would hit the same kink again
            fac = jnp.where(accept & c.rejected, jnp.minimum(fac, 1.0), fac)
            fac = jnp.clip(fac, FAC_MIN, FAC_MAX)
            fac = jnp.where(bad, 0.5, jnp.where(accept, fac, jnp.minimum(fac, 1.0)))
            if kink_lock is not None and stage_contacts:
                # a first rejection across a contact change (the toggle first seen at
                # stage state Y_k, so f's kink lies in (c_{k−1} h, c_k h)): the retry is
                # shortened to end inside that bracket (at 0.1 h at least), so that the
                # kink sits near an end of a step, where its error vanishes
                # (docs/integrators.md, "RKC2 as implemented")
                kb = jnp.clip(kf, 1, ns)
                c_lo = jnp.where(kb > 1, co[4, kb - 1], 0.0)
                c_hi = jnp.where(kb == ns, 1.0, co[4, kb])
                lock = jnp.maximum(c_lo + kink_lock * (c_hi - c_lo), FAC_MIN)
                locked = ~accept & ~bad & ok_num & (kf <= ns) & ~c.rejected
                fac = jnp.where(locked, lock, fac)
            h_next = jnp.minimum(h * fac, h_max)
            fault = (~ok_num) | (h_next < H_MIN)

            # the accepted step's sums, computed always and kept by a select on the
            # small arrays (no branch carrying the accumulators)
            # (the three-point rule over t_p, t_a, t_b: :func:`three_point`)
            al = three_point(h, (u_a - c.u_p) * dt_eff, c.have_p)  # (α_p, α_a, α_b), Σ = 1
            wp, wa, wb = (h / dt_eff * x for x in al)
            sp, cp = A.harmonic_weights(phase(c.u_p, n_step), Kh)
            sa, ca = A.harmonic_weights(phase(u_a, n_step), Kh)
            sb, cb = A.harmonic_weights(phase(u_b, n_step), Kh)
            gdot = sys1.gamma0 * omega  # dγ/dt = γ0 ω cos θ
            work = h * sys1.L**2 * gdot * (al[0] * c.sig_p * cp[0] + al[1] * ev.sigma * ca[0]
                                           + al[2] * eb.sigma * cb[0])
            diss = h * (al[0] * c.f2_p + al[1] * ev.f2 + al[2] * eb.f2) / sys1.zeta
            a = A.update_stress_weighted(acc, c.sig_p, sp, cp, wp)
            a = A.update_stress_weighted(a, ev.sigma, sa, ca, wa)
            a = A.update_stress_weighted(a, eb.sigma, sb, cb, wb)
            a = a._replace(sum_diag=a.sum_diag
                           + jnp.stack([work, diss, jnp.zeros_like(work)]))
            acc = acc._replace(**{f: jnp.where(accept, getattr(a, f), getattr(acc, f))
                                  for f in ("sum_sin", "sum_cos", "sum_diag")})

            def measured(sub):  # the measured cycle's trajectory, pair and contact sums
                a = acc._replace(**dict(zip(MEASURED, sub)))
                # t_p's last use: its whole weight, added once
                a = add_point(a, c.s_p, sp, cp, c.pend_p + wp, psig_p)
                a = a._replace(toggles=a.toggles + tog, prev_contact=eb.contact)
                return tuple(getattr(a, f) for f in MEASURED)

            keep_m = accept if static_m else accept & measure
            if measures:
                sub = tuple(getattr(acc, f) for f in MEASURED)
                sub = jax.lax.cond(keep_m, measured, lambda x: x, sub)
                acc = acc._replace(**dict(zip(MEASURED, sub)))

            # an error far above the tolerance: possibly an unstable mode (ρ too small);
            # restart the power iteration from the error vector, which that mode
            # dominates, and let ρ only grow. A step across a contact change (a kink of
            # f: the error of the step ∝ h²) explains one such rejection, not two in a
            # row, so the guard waits for the second there (it cost 10 evaluations after
            # each of ~70 % of the rejections, 17 % of all evaluations at ω = 1e-4)
            toggled = jnp.any(tog != 0)
            grow = ~accept & rho_guard & (err > GUARD_RATIO) & (~toggled | c.rejected)
            since = jnp.where(accept, st.since + 1, jnp.where(grow, RHO_EVERY, st.since))
            do_probe = since >= RHO_EVERY
            iters = jnp.where(grow, RHO_ITERS_GUARD, RHO_ITERS)  # the probe's, if any
            s_new = jnp.where(accept, ys, y0)
            prev = dict(sig_p=jnp.where(accept, ev.sigma, c.sig_p),
                        f2_p=jnp.where(accept, ev.f2, c.f2_p),
                        psig_p=jnp.where(accept, ev.psig, psig_p),
                        delta_p=jnp.where(accept, ev.delta, delta_p),
                        s_p=jnp.where(accept, y0, c.s_p),
                        u_p=jnp.where(accept, u_a, c.u_p), have_p=c.have_p | accept)
            ev = jax.tree.map(lambda b, a_: jnp.where(accept, b, a_), eb, ev)
            rho, v = jax.lax.cond(do_probe, probe, lambda o: (o[5], o[4]),
                                  (s_new, st.pairs, ev.gamma, ev.fz, st.v, st.rho, grow,
                                   iters, (y0, ys, h, f0, eb.v)))
            st = st._replace(
                s=s_new, h=h_next, rho=rho, v=v,
                since=jnp.where(do_probe, 0, since).astype(st.since.dtype),
                nfev=st.nfev + ns + jnp.where(do_probe, iters, 0),
                accepted=st.accepted + accept, rejected=st.rejected + ~accept,
                max_stages=jnp.where(accept, jnp.maximum(st.max_stages, ns), st.max_stages))
            # the next step starts with a list valid to half the skin: a rejected step
            # stays at y0, which passed that test before the step (or the list was just
            # built there), so only an accepted end can need a rebuild
            need = accept & (drift_b >= 0.5 * lp.skin)
            if log is not None:  # (c.st: the state at the step's start)
                rec = [(c.st.step.astype(h.dtype) + u_a - u0) * dt_eff, h, ns, err, accept,
                       cut if predict else False, c.rejected, jnp.sum(tog),
                       last | split, c.st.h, c.st.rho, jnp.where(do_probe, iters, 0), need]
                jax.debug.callback(log, jnp.stack([jnp.asarray(x, h.dtype) for x in rec]),
                                   ordered=False)
            pend = dict(pend_p=jnp.where(keep_m, c.pend_a + wa, c.pend_p),
                        pend_a=jnp.where(keep_m, wb, c.pend_a))
            return c._replace(st=st, tau=jnp.where(accept, tau_b, c.tau), ev=ev, **pend,
                              err_prev=jnp.where(accept, jnp.maximum(err, 1e-10),
                                                 c.err_prev),
                              h_prev=jnp.where(accept, h, c.h_prev), acc=acc,
                              done=accept & last, fault=c.fault | fault,
                              rejected=~accept, need=need, **prev)

        c = jax.lax.while_loop(cond, rebuild_then_steps, c0)
        acc = c.acc
        if measures:
            def flush(sub):  # the chunk's last two points, with the weight they gathered
                a = acc._replace(**dict(zip(MEASURED, sub)))
                sp, cp = A.harmonic_weights(phase(c.u_p, n_step), Kh)
                sb, cb = A.harmonic_weights(phase(u_at(c.tau), n_step), Kh)
                a = add_point(a, c.s_p, sp, cp, c.pend_p, c.psig_p)
                a = add_point(a, c.st.s, sb, cb, c.pend_a, c.ev.psig)
                return tuple(getattr(a, f) for f in MEASURED)

            sub = tuple(getattr(acc, f) for f in MEASURED)
            sub = flush(sub) if static_m else jax.lax.cond(
                measure, flush, lambda x: x, sub)
            acc = acc._replace(**dict(zip(MEASURED, sub)))
        out = c.st._replace(step=st.step + nsteps)
        return out, acc, c.fault

    return Stepper(init, advance)


@functools.lru_cache(maxsize=16)
def stepper(n_step: int, dt_eff: float, lp: ListParams, atol: float) -> Stepper:
    """:func:`rkc` with default options and the schedule as constants, one per schedule
    (its ``init`` programs are shared)."""
    return rkc(n_step, dt_eff, lp, atol)


@functools.lru_cache(maxsize=16)
def shared(lp: ListParams) -> Stepper:
    """:func:`rkc` with default options whose schedule ``(n_step, Δt_eff, atol)`` is data
    (``sched`` of ``init`` and ``advance``): one program per list size for every ω and
    tolerance, so a sweep over ω, or a second frequency in a process, compiles neither
    the chunk nor ``init`` again (3–5 s and 1–3 s at N = 256–1000 on this machine's
    cores; docs/integrators.md, "Through the command line")."""
    return rkc(None, None, lp, None)


def from_config(n_step: int, dt_eff: float, lp: ListParams, config) -> Stepper:
    """Factory used by :func:`jamshear.run` (``config`` is a ``RunConfig``): the
    :func:`shared` stepper of the list with the run's schedule attached."""
    return shared(lp)._replace(schedule=(float(n_step), float(dt_eff), float(config.atol)))
