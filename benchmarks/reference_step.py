"""One-thread compiled reference of jamshear's overdamped step (numba; ``pip install
jamshear[bench]``), for ``bench_step.py``.

It performs the same step as :func:`jamshear.dynamics.overdamped.overdamped` on one
sample with the same half pair list: strain ``γ_n = γ0 sin θ_n``, the shear-aware
rebuild test of :func:`jamshear.pairs.needs_rebuild`, harmonic pair forces with the
Lees–Edwards minimum image of :func:`jamshear.space.minimum_image`, the stress
``σ = (1/L²) Σ x_ij y_ij U'/r`` (paper Eq. 6), the Euler update
``s ← s + Δt B(γ)⁻¹ F / ζ`` and the step's work and dissipation. It is written the way
a careful hand-coded MD loop is: one pass over the pairs, the square root taken only for
pairs in contact. If the rebuild test fails it stops and returns the step index, and the
driver rebuilds the list with NumPy (never triggered in the benchmark; reported).
"""

from __future__ import annotations

import numpy as np

try:
    import numba
except ImportError as exc:  # pragma: no cover - depends on the environment
    raise ImportError("the reference step needs numba: pip install 'jamshear[bench]'") from exc


@numba.njit(cache=False, fastmath=False, nogil=True)
def run_steps(s, s_ref, gamma_ref, pi, pj, dij, count, L, gamma0, k, zeta, dt, n_step,
              step0, nsteps, r_cut, skin, out):
    """Advance ``s (N, 2)`` in place by up to ``nsteps`` steps from global step
    ``step0``; ``out = [Σ σ, Σ dissipated, Σ work]`` is accumulated in place.
    Returns the number of steps done (< nsteps: the list needs a rebuild)."""
    n = s.shape[0]
    fx = np.empty(n)
    fy = np.empty(n)
    two_pi = 2.0 * np.pi
    for it in range(nsteps):
        step = step0 + it
        theta = two_pi / n_step * (step % n_step)
        gamma = gamma0 * np.sin(theta)
        # shear-aware rebuild test (jamshear.pairs.needs_rebuild)
        m = 0.0
        for a in range(n):
            ux = s[a, 0] - s_ref[a, 0]
            uy = s[a, 1] - s_ref[a, 1]
            m = max(m, ux * ux + uy * uy)
        u = L * np.sqrt(m)
        if 2.0 * (1.0 + abs(gamma)) * u + abs(gamma - gamma_ref) * (r_cut + 2.0 * u) >= skin:
            return it
        for a in range(n):
            fx[a] = 0.0
            fy[a] = 0.0
        sig = 0.0
        for p in range(count):
            i = pi[p]
            j = pj[p]
            dsy = s[i, 1] - s[j, 1]
            dsy -= np.rint(dsy)
            ux = s[i, 0] - s[j, 0] + gamma * dsy
            ux -= np.rint(ux)
            dx = L * ux
            dy = L * dsy
            r2 = dx * dx + dy * dy
            d = dij[p]
            if r2 >= d * d:
                continue
            r = np.sqrt(r2)
            c = k * (d - r) / r
            fx[i] += c * dx
            fy[i] += c * dy
            fx[j] -= c * dx
            fy[j] -= c * dy
            sig -= dx * dy * c
        sig /= L * L
        inv = dt / (zeta * L)
        diss = 0.0
        for a in range(n):
            s[a, 0] += inv * (fx[a] - gamma * fy[a])
            s[a, 1] += inv * fy[a]
            diss += fx[a] * fx[a] + fy[a] * fy[a]
        theta_next = two_pi / n_step * ((step + 1) % n_step)
        out[0] += sig
        out[1] += dt * diss / zeta
        out[2] += sig * L * L * gamma0 * (np.sin(theta_next) - np.sin(theta))
    return nsteps


def build_pairs(s, diameters, L, gamma, r_cut, skin):
    """Half pair list ``i < j`` with Lees–Edwards separation below ``d_ij + skin`` (NumPy,
    the rule of :func:`jamshear.pairs.build` with ``skin=``, ``d_ij ≤ r_cut``):
    ``(i, j, dij)`` sorted by ``i N + j``."""
    n = s.shape[0]
    i, j = np.triu_indices(n, 1)
    ds = s[i] - s[j]
    dsy = ds[:, 1] - np.rint(ds[:, 1])
    ux = ds[:, 0] + gamma * dsy
    ux -= np.rint(ux)
    rad = np.minimum(0.5 * (diameters[i] + diameters[j]) + skin, r_cut + skin)
    keep = (L * ux) ** 2 + (L * dsy) ** 2 < rad * rad
    i, j = i[keep].astype(np.int32), j[keep].astype(np.int32)
    return i, j, 0.5 * (diameters[i] + diameters[j])


class Reference:
    """Driver: ``advance(nsteps)`` runs the compiled loop on one sample, rebuilding the
    list on the host when the test asks for it."""

    def __init__(self, s, diameters, L, gamma0, pairs_i, pairs_j, dij, *, n_step, dt,
                 r_cut, skin, k=1.0, zeta=1.0):
        self.s = np.array(s, np.float64)
        self.d = np.asarray(diameters, np.float64)
        self.L, self.gamma0, self.k, self.zeta = float(L), float(gamma0), float(k), float(zeta)
        self.n_step, self.dt, self.r_cut, self.skin = int(n_step), float(dt), r_cut, skin
        self.pi, self.pj = np.ascontiguousarray(pairs_i, np.int32), np.ascontiguousarray(pairs_j, np.int32)
        self.dij = np.ascontiguousarray(dij, np.float64)
        self.s_ref, self.gamma_ref = self.s.copy(), 0.0
        self.step, self.rebuilds = 0, 0
        self.out = np.zeros(3)

    def gamma(self, step):
        return self.gamma0 * np.sin(2 * np.pi / self.n_step * (step % self.n_step))

    def advance(self, nsteps: int):
        left = nsteps
        while left:
            done = run_steps(self.s, self.s_ref, self.gamma_ref, self.pi, self.pj, self.dij,
                             len(self.pi), self.L, self.gamma0, self.k, self.zeta, self.dt,
                             self.n_step, self.step, left, self.r_cut, self.skin, self.out)
            self.step += done
            left -= done
            if left:
                g = self.gamma(self.step)
                self.pi, self.pj, self.dij = build_pairs(self.s, self.d, self.L, g,
                                                         self.r_cut, self.skin)
                self.s_ref, self.gamma_ref = self.s.copy(), g
                self.rebuilds += 1
        return self
