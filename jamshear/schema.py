"""The file schema: datasets, shapes and units of every file kind jamshear writes.

One table per kind (packing, run, analysis, checkpoint). Writers take their ``units``
attributes from here (:func:`units`), :mod:`jamshear.result` builds and checks
:class:`~jamshear.result.RunResult` from the run table, and docs/file-format.md shows
the same tables (``python -m jamshear.schema`` prints them; a test keeps the page in step).

Shapes use ``S`` samples, ``N`` disks, ``K`` harmonics, ``C`` cycles (n_c), ``P`` pair
slots, ``T`` recorded phases (record_cycles × record_phases), ``M`` AQS strain steps per
cycle, ``m`` the longest period looked for (m_max), ``H`` reconstruction orders. Units
(docs/model.md §1): ``d0`` large-disk diameter, ``k`` spring constant, ``rad``, energy
``k d0^2``, force ``k d0``, stress in 2D ``k``; ``1`` marks a dimensionless number, a
count or a flag. Every HDF5 dataset jamshear writes carries its ``units`` attribute.
"""

from __future__ import annotations

from typing import NamedTuple


class Dataset(NamedTuple):
    """One dataset of a file kind."""

    name: str  # path inside the file ("fourier/R")
    dtype: str
    shape: str  # symbolic shape, sample axis first
    units: str  # "1" for dimensionless numbers, counts and flags
    meaning: str
    required: bool = True  # a reader refuses a file without it

    @property
    def field(self) -> str:
        """Attribute name in :class:`~jamshear.result.RunResult` (``/`` → ``_``)."""
        return self.name.replace("/", "_")

    @property
    def per_sample(self) -> bool:
        return self.shape.startswith("(S")


_D = Dataset

PACKING = (
    _D("positions", "float64", "(S, N, 2)", "d0",
       "real (lab) coordinates at γ = 0, wrapped into [0, L)²; fractional s = r / L"),
    _D("diameters", "float64", "(S, N)", "d0", "disk diameters d_i"),
    _D("box_size", "float64", "(S,)", "d0", "side L of the square box"),
    _D("phi", "float64", "(S,)", "1", "packing fraction φ = Σ π d_i²/4 / L²"),
    _D("energy", "float64", "(S,)", "k d0^2",
       "total energy U = Σ_{i<j} k/2 (d_ij − r_ij)² Θ(d_ij − r_ij)", False),
    _D("pressure", "float64", "(S,)", "k",
       "virial pressure P = −(1/2L²) Σ_{i<j} r_ij U'(r_ij) (positive when compressed)", False),
    _D("sigma", "float64", "(S,)", "k",
       "shear stress at γ = 0, σ = (1/L²) Σ_{i<j} x_ij y_ij U'(r_ij)/r_ij (paper Eq. 6)", False),
    _D("max_force", "float64", "(S,)", "k d0",
       "max over particles and components of |F_i| after the final minimisation", False),
    _D("z", "float64", "(S,)", "1", "contact number 2 N_c / (N − N_r) of the non-rattlers",
       False),
    _D("n_rattlers", "int64", "(S,)", "1",
       "N_r: particles with < 3 contacts after iterative removal", False),
    _D("n_contacts", "int64", "(S,)", "1", "N_c: overlapping pairs between non-rattlers", False),
    _D("seed", "int64", "(S,)", "1", "seed the sample came from", False),
    _D("phi_J", "float64", "(S,)", "1",
       "optional (--phi-j): jamming point by decompression until U/N < 1e-16", False),
)

RUN = (
    _D("G_storage", "float64", "(S,)", "k", "G' = G'_1 of the last cycle (paper Eq. 4)"),
    _D("G_loss", "float64", "(S,)", "k", "G'' = G''_1 of the last cycle (paper Eq. 5)"),
    _D("G_storage_n", "float64", "(S, K)", "k",
       "harmonics G'_n, n = 1..K, of the last cycle: σ = γ0 Σ_n (G'_n sin nθ + G''_n cos nθ)"),
    _D("G_loss_n", "float64", "(S, K)", "k", "harmonics G''_n of the last cycle"),
    _D("G_storage_cycle", "float64", "(S, C)", "k", "G' of every cycle", False),
    _D("G_loss_cycle", "float64", "(S, C)", "k", "G'' of every cycle", False),
    _D("G_storage_n_cycle", "float64", "(S, C, K)", "k", "G'_n of every cycle", False),
    _D("G_loss_n_cycle", "float64", "(S, C, K)", "k", "G''_n of every cycle", False),
    _D("strobe_positions", "float64", "(S, C+1, N, 2)", "d0",
       "positions at the cycle ends (γ = 0), entry 0 = the packing; unwrapped (r̃ = L s)"),
    _D("dr_m", "float64", "(S, C, m)", "d0",
       "dr_m(n) = Σ_i |r_i(nT) − r_i((n−m)T)|/N for cycles n = 1..n_c; +inf where n < m", False),
    _D("dr", "float64", "(S, C)", "d0", "dr(n) = min_m dr_m(n)", False),
    _D("period", "int32", "(S,)", "1",
       "smallest m with dr_m(n_c) < d_c (absorbing), else argmin_m", False),
    _D("absorbing", "bool", "(S,)", "1", "dr(n_c) < d_c (attribute d_c, default 1e-4 d0)",
       False),
    _D("fourier/R", "float64", "(S, N, 2)", "d0",
       "centre R_i = (1/2π)∮ r̃_i dθ of the last cycle (Eq. 9), wrapped into [0, L)²"),
    _D("fourier/a", "float64", "(S, K, N, 2)", "d0",
       "a_i⁽ⁿ⁾ = (1/π)∮ sin nθ r̃_i dθ, n = 1..K, last cycle (Eq. 10)"),
    _D("fourier/b", "float64", "(S, K, N, 2)", "d0",
       "b_i⁽ⁿ⁾ = (1/π)∮ cos nθ r̃_i dθ, n = 1..K, last cycle (Eq. 11)"),
    _D("N_cc", "int64", "(S,)", "1",
       "Σ_pairs ⌊t_p/2⌋, t_p = contact changes of pair p over the last cycle"),
    _D("contact_toggles", "int32", "(S, P)", "1",
       "t_p per pair slot (padding: i = j = N−1, t = 0; −1 in merged files)", False),
    _D("pair_G_storage", "float64", "(S, P)", "k",
       "per-pair share of G' of the last cycle, (1/πγ0)∮ σ_p sin θ dθ; same slots as "
       "contact_toggles", False),
    _D("pair_G_loss", "float64", "(S, P)", "k",
       "per-pair share of G'' of the last cycle, (1/πγ0)∮ σ_p cos θ dθ", False),
    _D("pair_i", "int32", "(S, P)", "1", "first disk of each pair slot", False),
    _D("pair_j", "int32", "(S, P)", "1", "second disk of each pair slot", False),
    _D("final_positions", "float64", "(S, N, 2)", "d0",
       "positions after the run (γ = 0), wrapped into [0, L)²", False),
    _D("trajectory/positions", "float64", "(S, T, N, 2)", "d0",
       "r̃ = L s, unwrapped, at record_phases phases of each of the last record_cycles cycles",
       False),
    _D("trajectory/sigma", "float64", "(S, T)", "k", "σ(θ) at the same phases", False),
    _D("trajectory/theta", "float64", "(T,)", "rad",
       "the phases θ_m = 2π round(m n_step/M)/n_step (shared by all samples)", False),
    _D("trajectory/z_mean", "float64", "(S, T)", "1",
       "mean contacts per particle at the same phases", False),
    _D("energy/work", "float64", "(S, C)", "k d0^2",
       "work done by the strain in each cycle, Σ_n σ_n L² (γ_{n+1} − γ_n)", False),
    _D("energy/dissipated", "float64", "(S, C)", "k d0^2",
       "energy dissipated in each cycle (overdamped: Σ_n Δt |F_n|²/ζ)", False),
    _D("energy/kinetic_sum", "float64", "(S, C)", "k d0^2",
       "Σ over the cycle's steps of the kinetic energy (0 when overdamped; not AQS)", False),
    _D("energy/potential", "float64", "(S, C+1)", "k d0^2",
       "potential energy at the cycle ends; W = D + ΔU (+ ΔK) per cycle to O(Δt)", False),
    _D("energy/kinetic", "float64", "(S, C+1)", "k d0^2",
       "kinetic energy at the cycle ends (not AQS)", False),
    _D("aqs/sigma", "float64", "(S, M)", "k", "AQS only: σ on the strain grid, last cycle",
       False),
    _D("aqs/gamma", "float64", "(S, M)", "1", "AQS only: the strain grid γ0 sin θ_m", False),
    _D("aqs/theta", "float64", "(M,)", "rad", "AQS only: θ_m = 2π m / M", False),
    _D("aqs/sigma_cycle", "float64", "(S, C, M)", "k", "AQS only: σ on the grid, every cycle",
       False),
    _D("aqs/dissipated", "float64", "(S, C)", "k d0^2",
       "AQS only: loop area L² ∮ σ dγ per cycle (trapezoid rule)", False),
    _D("aqs/iterations", "int64", "(S, C)", "1", "AQS only: minimiser iterations per cycle",
       False),
    _D("aqs/max_force", "float64", "(S,)", "k d0",
       "AQS only: largest max|F| after any minimisation", False),
    _D("diameters", "float64", "(S, N)", "d0", "the input diameters"),
    _D("box_size", "float64", "(S,)", "d0", "the input box sides L"),
    _D("phi", "float64", "(S,)", "1", "the input packing fractions"),
    _D("gamma0", "float64", "(S,)", "1", "strain amplitude γ0 per sample"),
    _D("sample_index", "int64", "(S,)", "1",
       "sweeps only: index of the sample in its packing file", False),
    _D("integrator/force_evaluations", "int64", "(S,)", "1",
       "force evaluations of the whole run (Euler: one per step; RKC: its stages)", False),
    _D("integrator/accepted_steps", "int64", "(S,)", "1",
       "accepted time steps of the whole run", False),
    _D("integrator/rejected_steps", "int64", "(S,)", "1",
       "rejected time steps (RKC error control; Euler: 0)", False),
    _D("integrator/max_stages", "int64", "(S,)", "1",
       "most force evaluations in one step (RKC stages; Euler: 1)", False),
)

ANALYSIS = (
    _D("G_T", "float64", "(S,)", "k", "first-order theory G'_T (paper Eq. 14)"),
    _D("Gpp_T", "float64", "(S,)", "k", "first-order theory G''_T (paper Eq. 15)"),
    _D("G_T1", "float64", "(S,)", "k", "affine X²Y²Ψ' term of G'_T"),
    _D("G_T2", "float64", "(S,)", "k", "affine Y²Ψ term of G'_T"),
    _D("G_T3", "float64", "(S,)", "k", "non-affine a⁽¹⁾ Ψ term of G'_T"),
    _D("G_T4", "float64", "(S,)", "k", "non-affine a⁽¹⁾ Ψ' term of G'_T"),
    _D("Gpp_T1", "float64", "(S,)", "k", "b⁽¹⁾ Ψ term of G''_T"),
    _D("Gpp_T2", "float64", "(S,)", "k", "b⁽¹⁾ Ψ' term of G''_T"),
    _D("higher_harmonic_ratio", "float64", "(S,)", "1",
       "√(Σ_{n≥2} G'_n² + G''_n²) / √(G'_1² + G''_1²)"),
    _D("dr", "float64", "(S,)", "d0", "dr = min_m dr_m at the last cycle"),
    _D("period", "int32", "(S,)", "1", "period m of the state (smallest m with dr_m < d_c if absorbing)"),
    _D("absorbing", "bool", "(S,)", "1", "dr(n_c) < d_c"),
    _D("a_magnitude", "float64", "(S, K)", "d0", "Σ_i |a_i⁽ⁿ⁾| / N per sample (paper Fig. 5a)"),
    _D("b_magnitude", "float64", "(S, K)", "d0", "Σ_i |b_i⁽ⁿ⁾| / N per sample"),
    _D("laos_n", "int64", "(K',)", "1", "odd orders n of the Chebyshev coefficients"),
    _D("laos_e", "float64", "(S, K')", "k", "elastic Chebyshev coefficients e_n"),
    _D("laos_v", "float64", "(S, K')", "k τ0", "viscous Chebyshev coefficients v_n"),
    _D("changing/G_T", "float64", "(S,)", "k",
       "G'_T over pairs whose contact changed in the last cycle", False),
    _D("changing/Gpp_T", "float64", "(S,)", "k", "G''_T over the same pairs", False),
    _D("persistent/G_T", "float64", "(S,)", "k", "G'_T over the other pairs", False),
    _D("persistent/Gpp_T", "float64", "(S,)", "k", "G''_T over the other pairs", False),
    _D("changing/G_storage", "float64", "(S,)", "k",
       "simulated G' over the changing pairs (sum of pair_G_storage)", False),
    _D("changing/G_loss", "float64", "(S,)", "k", "simulated G'' over the changing pairs",
       False),
    _D("persistent/G_storage", "float64", "(S,)", "k", "simulated G' over the other pairs",
       False),
    _D("persistent/G_loss", "float64", "(S,)", "k", "simulated G'' over the other pairs", False),
    _D("reconstructed/n_modes", "int64", "(H,)", "1",
       "number of Fourier modes used to rebuild the loop", False),
    _D("reconstructed/G_storage", "float64", "(S, H)", "k",
       "G' of the exact stress along the loop rebuilt from its first n Fourier modes", False),
    _D("reconstructed/G_loss", "float64", "(S, H)", "k", "G'' of the same", False),
)

CHECKPOINT = (
    _D("state/s", "float64", "(S, N, 2)", "1", "fractional positions s = r̃ / L"),
    _D("state/...", "float64", "(S, ...)", "see the stepper",
       "other stepper state (velocities [d0/τ0], contact flags, toggles)"),
    _D("pairs/...", "int32", "(S, P)", "1", "the pair list (i, j, mask, count, overflow, …)"),
    _D("acc/...", "float64", "(S, ...)", "see accumulate.py",
       "running sums of the accumulators (Fourier sums [d0], pair sums [k])"),
    _D("tracker/...", "float64", "(S, C, ...)", "as the run file",
       "per-cycle records (G_cycle [k], strobe [d0], energy flow [k d0^2], …)"),
    _D("__meta__", "uint8", "(bytes,)", "1",
       "JSON: packing hash, run parameters, pair capacity, position of the next chunk"),
)

KINDS = {"packings": PACKING, "run": RUN, "analysis": ANALYSIS, "checkpoint": CHECKPOINT}


def units(kind: str, prefix: str = "") -> dict[str, str]:
    """``{dataset name: units}`` of a file kind (names prefixed with ``prefix``)."""
    return {prefix + d.name: d.units for d in KINDS[kind]}


def by_name(kind: str) -> dict[str, Dataset]:
    return {d.name: d for d in KINDS[kind]}


def markdown(kind: str) -> str:
    """The dataset table of docs/file-format.md for ``kind``."""
    rows = ["| dataset | dtype | shape | units | meaning |", "|---|---|---|---|---|"]
    for d in KINDS[kind]:
        opt = "" if d.required else " *(optional)*"
        rows.append(f"| `{d.name}` | {d.dtype} | {d.shape} | `{d.units}` | "
                    f"{d.meaning.replace('|', chr(92) + '|')}{opt} |")
    return "\n".join(rows)


if __name__ == "__main__":  # python -m jamshear.schema [kind …]
    import sys

    for kind in sys.argv[1:] or list(KINDS):
        print(f"<!-- schema:{kind} -->\n{markdown(kind)}\n<!-- /schema:{kind} -->\n")
