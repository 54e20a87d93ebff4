"""The runs behind the paper's figures: scales (recipes), the jobs they plan, their cost
model, and running / caching / reading one job's run file.

Nothing here draws or writes text: :mod:`jamshear.reproduce.figures` turns the run files
into figures and :mod:`jamshear.reproduce.report` into ``report.md``.

Scales (docs/reproduce.md):

* ``tiny``: N = 64, 2 samples, ω = 0.05, 3 cycles — the whole set in a minute or two
  (tests, CI, notebooks). Physics is only indicative (finite size, short n_c).
* ``quick``: N = 256, 4 samples, ω = 1e-2 (and 1e-3 for the frequency figures),
  n_c = 20; the yield runs at N = 1000, n_c = 100 (N = 256 stays absorbing far above
  the paper's γ_c). ~80 min on a 2-core CPU with ``jamshear --cpu-devices 2``.
* ``paper``: N = 1000, ω = 1e-4 (1e-3…1e-5 for the frequency figures), n_c = 20 and
  100 for yielding: a GPU job; only the estimate is printed unless ``yes=True``.

φ_J: ``phi_j="published"`` uses 0.841 (the paper's value); ``"packing"`` estimates φ_J
per sample by decompressing the lowest-φ packings (:func:`jamshear.packing.estimate_phi_j`,
all φ share the compression path of one seed) and uses the ensemble mean.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path

import numpy as np

from jamshear.checks import ParameterError

PUBLISHED_PHI_J = 0.841
PHIS = (0.870, 0.860, 0.850, 0.845)
# Wall seconds on one device (one core of the 2-core CPU, quiet machine): per sample
# per step, per particle per step, per particle per recorded phase (host-side
# observation), and per sample per AQS strain step (FIRE to 1e-12, ~1000 iterations);
# fitted to the quick-scale runs with ``jamshear --cpu-devices 2`` (N = 256, B = 56 per
# device: 18.6 µs per sample-step; N = 1000, B = 48: 48 µs, production chunk with the
# stress sums and list rebuilds included; AQS N = 256: 876 s for 8 samples × 2000 steps).
# Fitted before the third round of engine speed-ups (benchmarks/README.md), which made a
# `jamshear --cpu-devices 2 run` of 16 N = 1000 samples × 3 cycles 54 → 46 s end to end:
# the estimates err ~15 % high for the dynamics jobs.
CPU_COST = {"sample_step": 5e-6, "particle_step": 4.3e-8, "record_particle": 1e-6,
            "aqs_step": 0.055,
            # underdamped leapfrog / overdamped Euler cost per step: the quick scale's
            # underdamped run took 168 s where the Euler formula gives 65 s
            "underdamped_factor": 2.6,
            # RKC: seconds per force evaluation of one sample (samples run one after the
            # other, lax.map), a + b N, refitted in session 10 to the medium scale's
            # production runs on one core (37–40 µs at N = 1000: the sweep parts at φ = 0.87, 0.86, 0.85,
            # results/README.md) and to bench_integrators.py on the same core (9.9 µs
            # at N = 256, 31.5 at N = 1000, one sample, no recording) × 1.2. The first
            # fit (58 µs at N = 256, 170 at N = 1000, a loaded machine and older code)
            # put the sweep parts at 3.4× their wall time.
            "rkc_eval_sample": 3e-6, "rkc_eval_particle": 3.5e-8}
# RKC force evaluations per cycle of one sample against ω (atol = 1e-8): the medium
# scale's ω runs (N = 1000, φ = 0.87, γ0 ∈ {1e-3, 1e-2, 2e-2}, 4 packings, every cycle
# from rest counted: 10 cycles at 1e-3 and 1e-4, 4 at 1e-5). Log–log interpolated in ω,
# extrapolated beyond the ends. Plastic samples need more: 3.0e5 per cycle at ω = 1e-4
# for γ0 = 0.05 at φ = 0.87 (all plastic), 1.7e5–1.8e5 for the φ = 0.86 and 0.85 sweep
# parts (a quarter of their samples at γ0 = 0.05, some plastic at 0.01–0.02 too).
RKC_EVALS_PER_CYCLE = {1e-3: 3.25e4, 1e-4: 1.09e5, 1e-5: 4.23e5}
# groups with γ0 ≥ RKC_PLASTIC_GAMMA0 count RKC_PLASTIC_FACTOR × those evaluations
# (2.8: 3.04e5 / 1.09e5, fitted on the φ = 0.87, γ0 = 0.05 part against the ω = 1e-4
# run; it depends on γ0 only, not on φ); with it the φ = 0.86, 0.85 and 0.845 parts,
# not used in the fit, are estimated at 963 s against 1 088, 1 054 and 979 s run
RKC_PLASTIC_GAMMA0, RKC_PLASTIC_FACTOR = 0.05, 2.8


def rkc_evals_per_cycle(omega: float) -> float:
    """Force evaluations per cycle of one RKC sample (log–log in ω, RKC_EVALS_PER_CYCLE)."""
    w = np.log(sorted(RKC_EVALS_PER_CYCLE))
    e = np.log([RKC_EVALS_PER_CYCLE[x] for x in sorted(RKC_EVALS_PER_CYCLE)])
    x = np.log(omega)
    if x <= w[0]:
        j = 0
    elif x >= w[-1]:
        j = len(w) - 2
    else:
        j = int(np.searchsorted(w, x)) - 1
    slope = (e[j + 1] - e[j]) / (w[j + 1] - w[j])
    return float(np.exp(e[j] + slope * (x - w[j])))


@dataclasses.dataclass(frozen=True)
class Recipe:
    scale: str
    N: int
    samples: int
    omega: float  # main frequency [1/τ0] (Figs. 1, 2, 3a, 5b and most S figures)
    gamma0: tuple  # γ0 sweep at the main frequency
    cycles: int  # n_c of the moduli runs
    omegas: tuple  # frequency sweep at φ = 0.87 (Figs. 3b, 5a, S11, S12, S14)
    omega_gamma0: tuple  # γ0 of the frequency sweep: the smallest is the Kelvin–Voigt check
    omega_cycles: int
    yield_N: int  # yield runs (Figs. S7, S8, brackets of Figs. 2, S13)
    yield_samples: int
    yield_cycles: int
    yield_gamma0: tuple
    phis: tuple = PHIS
    dt: float = 0.05
    record_phases: int = 64
    phi_j: str = "published"
    seed: int = 1
    aqs_steps: int = 200  # AQS strain steps per cycle (Fig. 3b, ω → 0)
    underdamped_phis: tuple = (0.870, 0.860)
    underdamped_gamma0: tuple | None = None  # default: the main γ0 sweep
    # overdamped integrator of every overdamped run (docs/integrators.md); each recipe
    # names it: "euler" (fixed Δt = dt, the paper's scheme) or "rkc" (adaptive, to atol)
    integrator: str | None = None
    atol: float = 1e-8  # RKC tolerance on positions [d0]
    # Extras of the medium scale (the defaults keep tiny / quick / paper as they were):
    # omega_cycles may give one n_c per ω of ``omegas``; aqs_steps may be a series of M
    # (strain steps per cycle: convergence of the AQS limit); yield_N = 0 plans no yield
    # runs (brackets from the sweep); the underdamped runs may have their own N, samples
    # and n_c; separate_sweep puts the sweep groups that an ω run does not already hold
    # into jobs of their own, one per φ (resumable parts; the figures join them again).
    aqs_cycles: int | None = None  # default: omega_cycles (of the lowest ω)
    aqs_gamma0: tuple | None = None  # default: the omega_gamma0 ≥ 1e-3
    underdamped_N: int | None = None  # default: N
    underdamped_samples: int | None = None  # default: samples
    underdamped_cycles: int | None = None  # default: cycles
    separate_sweep: bool = False
    # More samples for the frequency sweep at φ0 = max(phis) only, where the residual
    # loss is decided (docs/reproduce.md): omega_extra_samples packings of their own
    # (seed omega_extra_seed, prepared as the main ones, kept at φ0) run at
    # omega_extra_gamma0 in jobs of their own (part "extra", every ω); the figures join
    # them to the ω runs. 0 plans none.
    omega_extra_samples: int = 0
    omega_extra_gamma0: tuple = ()
    omega_extra_seed: int = 2

    def cycles_at(self, omega: float) -> int:
        """n_c of the frequency-sweep run at ``omega``."""
        c = self.omega_cycles
        if isinstance(c, (tuple, list)):
            return int(c[[float(w) for w in self.omegas].index(float(omega))])
        return int(c)

    @property
    def aqs_series(self) -> tuple:
        """Strain steps per cycle M of the AQS runs (the last is the figures' main one)."""
        a = self.aqs_steps
        return tuple(int(x) for x in a) if isinstance(a, (tuple, list)) else (int(a),)


RECIPES = {
    "tiny": Recipe("tiny", 64, 2, 0.05, (1e-3, 0.02, 0.1), 3, (0.5, 0.2, 0.05),
                   (1e-7, 0.01, 0.02), 3, 64, 2, 3, (1e-3, 0.02, 0.1),
                   record_phases=24, aqs_steps=32, underdamped_gamma0=(0.02,),
                   integrator="euler"),
    # quick: Euler, as its committed report (docs/figures/quick_report.md) was computed;
    # naming it keeps that report reproducible whatever the library's default becomes
    "quick": Recipe("quick", 256, 4, 1e-2, (1e-3, 3e-3, 0.01, 0.02, 0.04, 0.08, 0.15), 20,
                    (1e-2, 3e-3, 1e-3), (1e-7, 0.01, 0.02), 10, 1000, 4, 100,
                    (0.01, 0.02, 0.03, 0.04, 0.05, 0.08), phi_j="packing",
                    underdamped_gamma0=(1e-3, 0.01, 0.02, 0.04), integrator="euler"),
    # medium: the paper's N and ω on one CPU core in a few hours (docs/reproduce.md):
    # RKC for every overdamped run (12–17× and 41–85× fewer force evaluations than
    # Euler at ω = 1e-4 and 1e-5, docs/integrators.md), the underdamped leapfrog at N = 256
    "medium": Recipe("medium", 1000, 4, 1e-4, (1e-3, 0.01, 0.02, 0.05), 10,
                     (1e-3, 1e-4, 1e-5), (1e-3, 1e-2, 2e-2), (10, 10, 10),
                     0, 0, 0, (), phi_j="packing", aqs_steps=(64, 128, 256),
                     aqs_cycles=4, aqs_gamma0=(0.01,),
                     underdamped_N=256, underdamped_samples=4,
                     underdamped_cycles=4, underdamped_phis=(0.870,),
                     underdamped_gamma0=(1e-6, 1e-3, 0.01, 0.02), integrator="rkc",
                     atol=1e-8, separate_sweep=True, omega_extra_samples=12,
                     omega_extra_gamma0=(0.01, 0.02)),
    "paper": Recipe("paper", 1000, 10, 1e-4,
                    (1e-3, 2e-3, 5e-3, 0.01, 0.02, 0.03, 0.04, 0.05, 0.08, 0.1, 0.15, 0.2), 20,
                    (1e-3, 1e-4, 1e-5), (1e-7, 0.01, 0.02), 20, 1000, 10, 100,
                    (0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.08, 0.1), record_phases=256,
                    phi_j="packing", aqs_steps=1000, integrator="rkc"),
}

# figure -> (job kinds it needs, job kinds it uses when present)
FIGURES = {
    "fig1_trajectories": (("sweep",), ()),
    "fig2_storage": (("sweep",), ("yield",)),
    "fig3_loss": (("sweep", "omega"), ("aqs",)),
    "fig3b_residual": (("omega",), ("aqs",)),
    "fig4_schematic": ((), ()),
    "fig5_fourier": (("sweep", "omega"), ()),
    "figS_moduli_vs_cycles": (("sweep",), ()),
    "figS_dr_vs_cycles": (("yield",), ()),
    "figS_dr_vs_gamma0": (("yield",), ()),
    "figS_stress_strain": (("sweep",), ()),
    "figS_trajectories_omega": (("omega",), ()),
    "figS_loss_full": (("sweep",), ("yield",)),
    "figS_kelvin_voigt": (("omega",), ()),
    "figS_reconstruction": (("sweep",), ()),
    "figS_ncc": (("sweep",), ()),
    "figS_theory_components": (("sweep",), ()),
    "figS_harmonics": (("sweep",), ()),
    "figS_underdamped_trajectory": (("underdamped",), ()),
    "figS_underdamped_fourier": (("underdamped",), ()),
    "figS_underdamped": (("underdamped",), ()),
    "figS_energy_balance": (("underdamped",), ()),
}


@dataclasses.dataclass
class Job:
    """One batched run: every (φ, γ0) group with ``samples`` packings each.

    ``integrator``/``atol``: the overdamped time stepper (docs/integrators.md);
    ``aqs_steps``: strain steps per cycle M of an AQS job; ``part``: a tag that keeps a
    job apart from another one with the same (N, ω, n_c, samples, dynamics) (its own
    file and checkpoint: e.g. the medium scale's γ0 sweep beside its ω run)."""

    kinds: list
    N: int
    omega: float
    cycles: int
    samples: int
    groups: list  # [(phi, gamma0)]
    dynamics: str = "overdamped"
    integrator: str = "euler"
    atol: float | None = None
    aqs_steps: int | None = None
    part: str = ""
    packing_set: str = ""  # "" the recipe's packings (φ-major); "extra": the φ0 extras

    @property
    def name(self) -> str:
        if self.dynamics == "aqs":
            base = f"aqs_N{self.N}_nc{self.cycles}_S{self.samples}"
        else:
            base = f"{self.dynamics}_N{self.N}_w{self.omega:g}_nc{self.cycles}_S{self.samples}"
        if self.dynamics == "overdamped" and self.integrator != "euler":
            base += f"_{self.integrator}"
        return base + (f"_{self.part}" if self.part else "")

    def key(self, recipe: Recipe) -> dict:
        """What the cached file must have been made with (Euler keys as before RKC, so
        files of the quick scale stay valid)."""
        k = {"N": self.N, "omega": self.omega, "cycles": self.cycles,
             "samples": self.samples, "dynamics": self.dynamics, "dt": recipe.dt,
             "groups": [list(g) for g in sorted(self.groups)],
             "record_phases": recipe.record_phases, "seed": recipe.seed,
             "aqs_steps": self.aqs_steps if self.dynamics == "aqs" else None}
        if self.dynamics == "overdamped" and self.integrator != "euler":
            k.update(integrator=self.integrator, atol=self.atol)
        if self.packing_set:
            k.update(packing_set=self.packing_set, packing_seed=recipe.omega_extra_seed)
        return k

    def steps(self) -> int:
        """Time steps of an Euler / leapfrog run (RKC: the points of its phase grid)."""
        from jamshear.protocol import steps_per_cycle

        return self.cycles * steps_per_cycle(self.omega, 0.05)


def plan(recipe: Recipe) -> list[Job]:
    """All jobs of a recipe (independent of the figures selected, so caching is too);
    jobs with equal (N, ω, n_c, samples, dynamics, part) are merged into one batch.
    Jobs run cheapest first (by :func:`estimate`), so an interrupted reproduce has
    finished as many complete runs as it could."""
    r = recipe
    if r.integrator not in ("euler", "rkc"):
        raise ParameterError(f"recipe {r.scale!r}: integrator={r.integrator!r} must be "
                             "named ('euler' or 'rkc'; docs/integrators.md)")
    phi0 = max(r.phis)
    od = {"integrator": r.integrator, "atol": r.atol if r.integrator == "rkc" else None}
    jobs = [Job(["omega"], r.N, w, r.cycles_at(w), r.samples,
                [(phi0, g) for g in r.omega_gamma0], **od) for w in r.omegas]
    sweep = [(p, g) for p in r.phis for g in r.gamma0]
    if r.separate_sweep:
        # the groups an ω run already holds stay there; the rest go into one part per φ
        # (its own file and checkpoint: a part finishes in under an hour of one core, so
        # a session that cannot run the whole sweep still commits whole parts)
        held = {g for j in jobs if j.omega == r.omega and j.cycles == r.cycles
                for g in j.groups}
        for j in jobs:
            if j.omega == r.omega and j.cycles == r.cycles:
                j.kinds.append("sweep")
        for p in r.phis:
            grp = [x for x in sweep if x[0] == p and x not in held]
            if grp:
                jobs.append(Job(["sweep"], r.N, r.omega, r.cycles, r.samples, grp,
                                part=f"sweep_phi{p:g}", **od))
    elif sweep:
        jobs.insert(0, Job(["sweep"], r.N, r.omega, r.cycles, r.samples, sweep, **od))
    if r.omega_extra_samples:
        if not r.omega_extra_gamma0:
            raise ParameterError(f"recipe {r.scale!r}: omega_extra_samples="
                                 f"{r.omega_extra_samples} needs omega_extra_gamma0")
        if r.omega_extra_seed == r.seed:
            raise ParameterError(f"recipe {r.scale!r}: omega_extra_seed="
                                 f"{r.omega_extra_seed} must differ from seed={r.seed} "
                                 "(the extras would repeat the main packings)")
        jobs += [Job(["omega"], r.N, w, r.cycles_at(w), r.omega_extra_samples,
                     [(phi0, g) for g in r.omega_extra_gamma0], part="extra",
                     packing_set="extra", **od) for w in r.omegas]
    if r.yield_N:
        jobs.append(Job(["yield"], r.yield_N, r.omega, r.yield_cycles, r.yield_samples,
                        [(p, g) for p in r.phis for g in r.yield_gamma0], **od))
    aqs_g = r.aqs_gamma0 or tuple(g for g in r.omega_gamma0 if g >= 1e-3)
    series = r.aqs_series
    for M in series:
        jobs.append(Job(["aqs"], r.N, 0.0, r.aqs_cycles or r.cycles_at(min(r.omegas)),
                        r.samples, [(phi0, g) for g in aqs_g], "aqs", aqs_steps=M,
                        part=f"M{M}" if len(series) > 1 else ""))
    jobs.append(Job(["underdamped"], r.underdamped_N or r.N, r.omega,
                    r.underdamped_cycles or r.cycles, r.underdamped_samples or r.samples,
                    [(p, g) for p in r.underdamped_phis
                     for g in (r.underdamped_gamma0 or r.gamma0)], "underdamped"))
    merged: dict[tuple, Job] = {}
    for j in jobs:
        k = (j.N, j.omega, j.cycles, j.samples, j.dynamics, j.part, j.aqs_steps)
        if k in merged:
            m = merged[k]
            m.kinds += [x for x in j.kinds if x not in m.kinds]
            m.groups += [g for g in j.groups if g not in m.groups]
        else:
            merged[k] = j
    # cheapest first (stable): an interrupted reproduce has finished the most runs
    return sorted(merged.values(), key=lambda j: estimate(j, recipe)["cpu_seconds"])


CHEAP_OPTIONAL = {"aqs"}  # optional kinds run whenever a selected figure can use them


def needed_jobs(jobs: list[Job], figures, recipe: Recipe | None = None,
                out: Path | None = None) -> list[Job]:
    """Jobs the figures need; an optional kind (e.g. the yield runs for the brackets of
    Fig. 2) is added only when cheap, already cached, or needed by another figure."""
    kinds = set()
    for f in figures:
        kinds |= set(FIGURES[f][0])
    sel = [j for j in jobs if kinds & set(j.kinds)]
    for f in figures:
        for k in FIGURES[f][1]:
            for j in jobs:
                if k in j.kinds and j not in sel and (
                        k in CHEAP_OPTIONAL or (out is not None and cached(j, recipe, out))):
                    sel.append(j)
    return [j for j in jobs if j in sel]  # in the plan's order: cheapest first


def estimate(job: Job, recipe: Recipe, devices: int = 1) -> dict:
    """Particle-steps and a wall-time estimate (``CPU_COST``) of one job whose samples
    are split over ``devices`` CPU devices (cores).

    Euler / leapfrog: steps × samples per device × (a + b N) (+ the recorded phases);
    RKC: samples per device × n_c × force evaluations per cycle (RKC_EVALS_PER_CYCLE at
    this ω, × RKC_PLASTIC_FACTOR for the groups at γ0 ≥ RKC_PLASTIC_GAMMA0) × seconds
    per evaluation (a + b N); AQS: strain steps × samples × 0.055 s
    × N/256. Returns samples, steps, particle_steps, force_evaluations, cpu_seconds."""
    S = job.samples * len(job.groups)
    if job.dynamics == "aqs":  # one device, samples vmapped; cost ∝ N (FIRE iterations)
        steps = job.cycles * (job.aqs_steps or recipe.aqs_series[-1])
        ps = S * job.N * steps
        sec = steps * S * CPU_COST["aqs_step"] * job.N / 256
        return {"samples": S, "steps": steps, "particle_steps": ps,
                "force_evaluations": float("nan"), "cpu_seconds": sec}
    steps = job.steps()
    records = 2 * recipe.record_phases
    per_device = -(-S // max(1, devices))
    rec = records * S * job.N * CPU_COST["record_particle"]
    if job.dynamics == "overdamped" and job.integrator == "rkc":
        plastic = np.mean([RKC_PLASTIC_FACTOR if g >= RKC_PLASTIC_GAMMA0 else 1.0
                           for _, g in job.groups])
        ev = rkc_evals_per_cycle(job.omega) * job.cycles * plastic
        sec = per_device * ev * (CPU_COST["rkc_eval_sample"]
                                 + job.N * CPU_COST["rkc_eval_particle"]) + rec
        return {"samples": S, "steps": steps, "particle_steps": S * job.N * ev,
                "force_evaluations": S * ev, "cpu_seconds": sec}
    f = CPU_COST["underdamped_factor"] if job.dynamics == "underdamped" else 1.0
    sec = f * steps * per_device * (CPU_COST["sample_step"]
                                    + job.N * CPU_COST["particle_step"]) + rec
    return {"samples": S, "steps": steps, "particle_steps": S * job.N * steps,
            "force_evaluations": float(S * steps), "cpu_seconds": sec}


# ------------------------------------------------------------------ packings and runs


def _prepare_and_compress(N: int, phis: tuple, samples: int, seed: int) -> list:
    """``samples`` packings prepared at ``phis[0]`` and compressed step by step through
    the rest (docs/model.md §3): one :class:`~jamshear.io.Packings` per φ, in order."""
    from jamshear import packing as PK
    from jamshear.io import Packings

    pk0, _, _ = PK.prepare(N, phis[0], samples, seed=seed)
    parts, r, L = [pk0], pk0.positions, pk0.box_size
    for phi in phis[1:]:
        r, L = PK.compress(r, pk0.diameters, L, phi)
        parts.append(Packings(np.asarray(r), pk0.diameters, np.asarray(L),
                              PK.packing_fraction(pk0.diameters, L)))
    return parts


def packings_for(recipe: Recipe, N: int, samples: int, out: Path, log=print):
    """Packings of every φ (φ-major, ``samples`` each), cached; returns
    ``(Packings, phi_J per sample or None)``. All φ come from one seed: the lowest φ is
    prepared, then compressed step by step to the next (docs/model.md §3 protocol)."""
    from jamshear import packing as PK
    from jamshear.io import Packings, read_packings, write_packings

    path = out / f"packings_N{N}.h5"
    phis = tuple(sorted(recipe.phis))
    want = {"N": N, "samples": samples, "phis": list(phis), "seed": recipe.seed,
            "phi_j_mode": recipe.phi_j}
    if path.exists():
        pk, attrs = read_packings(path)
        if _same(attrs.get("recipe_key"), want):
            pj = attrs.get("phi_J_samples")
            return pk, (np.asarray(pj) if pj is not None else None)
    t0 = time.time()
    log(f"preparing {samples} packings of N={N} at phi={phis[0]} then compressing ...")
    parts = _prepare_and_compress(N, phis, samples, recipe.seed)
    pk0 = parts[0]
    pj = None
    if recipe.phi_j == "packing":
        log("estimating phi_J per sample by decompression ...")
        pj = PK.estimate_phi_j(pk0.positions, pk0.diameters, pk0.box_size)
    order = [phis.index(p) for p in recipe.phis]
    pk = Packings(*(np.concatenate([getattr(parts[i], f) for i in order])
                    for f in Packings._fields))
    st = PK.packing_stats(pk.positions, pk.diameters, pk.box_size)
    attrs = {"recipe_key": json.dumps(want), "N": N, "seed": recipe.seed}
    if pj is not None:
        attrs["phi_J_samples"] = [float(x) for x in pj]
    write_packings(path, pk, {"pressure": st.pressure, "z": st.z, "energy": st.energy}, attrs)
    log(f"  packings done in {time.time() - t0:.0f} s")
    return pk, pj


def extra_packings_for(recipe: Recipe, N: int, out: Path, log=print):
    """The recipe's ``omega_extra_samples`` packings at φ0 = max(phis), cached in
    ``out/packings_N<N>_extra.h5``: made as :func:`packings_for` makes the main ones
    (prepared at the lowest φ, compressed step by step) from ``omega_extra_seed``, only
    the φ0 ones kept; no φ_J (the frequency sweep does not use it)."""
    from jamshear import packing as PK
    from jamshear.io import read_packings, write_packings

    path = out / f"packings_N{N}_extra.h5"
    phis = tuple(sorted(recipe.phis))
    n = recipe.omega_extra_samples
    want = {"N": N, "samples": n, "phis": list(phis), "keep_phi": phis[-1],
            "seed": recipe.omega_extra_seed}
    if path.exists():
        pk, attrs = read_packings(path)
        if _same(attrs.get("recipe_key"), want):
            return pk
    t0 = time.time()
    log(f"preparing {n} extra packings of N={N} at phi={phis[0]}, compressing to "
        f"{phis[-1]} ...")
    pk = _prepare_and_compress(N, phis, n, recipe.omega_extra_seed)[-1]
    st = PK.packing_stats(pk.positions, pk.diameters, pk.box_size)
    write_packings(path, pk, {"pressure": st.pressure, "z": st.z, "energy": st.energy},
                   {"recipe_key": json.dumps(want), "N": N, "seed": recipe.omega_extra_seed})
    log(f"  extra packings done in {time.time() - t0:.0f} s")
    return pk


def join_packings(main, extra):
    """The main packings followed by the extras (one index space: see
    :func:`packing_indices`)."""
    from jamshear.io import Packings

    if extra is None:
        return main
    return Packings(*(np.concatenate([np.asarray(getattr(main, f)), np.asarray(getattr(extra, f))])
                      for f in Packings._fields))


def packing_indices(job: Job, recipe: Recipe, samples_per_phi: int) -> np.ndarray:
    """Index of each sample of ``job`` (group-major) into the joined packings of its N:
    the main ones φ-major with ``samples_per_phi`` each, then the φ0 extras."""
    idx = []
    for phi, _ in job.groups:
        if job.packing_set == "extra":
            if not np.isclose(phi, max(recipe.phis)):
                raise ParameterError(f"job {job.name}: extra packings exist at "
                                     f"phi={max(recipe.phis)} only, not {phi}")
            base = len(recipe.phis) * samples_per_phi
        else:
            base = list(recipe.phis).index(phi) * samples_per_phi
        idx += [base + s for s in range(job.samples)]
    return np.asarray(idx, int)


def _select(pk, recipe: Recipe, job: Job, samples_per_phi: int):
    g0 = [g for _, g in job.groups for _ in range(job.samples)]
    return pk.select(packing_indices(job, recipe, samples_per_phi)), np.asarray(g0)


class _Progress:
    """Run hook: one log line per finished cycle (wall time, median G', G'' of the
    batch), and the wall seconds spent on the job so far in ``<name>.wall`` (kept over
    interruptions, so a resumed job reports its whole cost)."""

    def __init__(self, job: Job, path: Path, log):
        self.job, self.log, self.wall = job, log, path.with_suffix(".wall")
        self.before = float(self.wall.read_text()) if self.wall.exists() else 0.0
        self.t0 = time.time()

    def spent(self) -> float:
        return self.before + time.time() - self.t0

    def save(self):
        self.wall.write_text(f"{self.spent():.1f}")

    def cycle_end(self, cycle, info):
        self.save()
        self.log(f"  {self.job.name}: cycle {cycle}/{self.job.cycles}, {self.spent():.0f} s "
                 f"so far; median G' {np.median(info['G_storage']):.4g}, G'' "
                 f"{np.median(info['G_loss']):.4g}", flush=True)


def run_job(job: Job, recipe: Recipe, pk_all, samples_per_phi: int, out: Path, log=print):
    """Run (or resume) one job and write ``out/runs/<name>.h5``; returns the wall seconds
    spent on it (over all calls, if it was interrupted and resumed)."""
    from jamshear import oscillatory as R
    from jamshear.io import packing_hash

    pk, g0 = _select(pk_all, recipe, job, samples_per_phi)
    path = out / "runs" / f"{job.name}.h5"
    path.parent.mkdir(parents=True, exist_ok=True)
    ckpt = path.with_suffix(".ckpt")
    meta = {"reproduce_key": json.dumps(job.key(recipe)), "phi_nominal":
            [float(p) for p, _ in job.groups for _ in range(job.samples)]}
    hook = _Progress(job, path, _flushing(log))
    if job.dynamics == "aqs":
        from jamshear.aqs import run_aqs

        res = run_aqs(pk, g0, job.cycles, steps_per_cycle=job.aqs_steps, meta=meta,
                      record_cycles=min(2, job.cycles))
    else:
        od = job.dynamics == "overdamped"
        cfg = R.make_config(g0, job.omega, samples=pk.n_samples, dt=recipe.dt,
                            cycles=job.cycles, record_phases=recipe.record_phases,
                            dynamics=job.dynamics,
                            integrator=job.integrator if od else "euler",
                            **({"atol": job.atol} if od and job.atol else {}))
        resume = ckpt.exists()
        if resume:
            log(f"  resuming {job.name} from {ckpt.name}")
        try:
            res = R.run(pk, cfg, checkpoint=ckpt, resume=resume, progress=False, meta=meta,
                        hook=hook)
        except ParameterError:
            if not resume:
                raise
            log(f"  checkpoint {ckpt.name} does not match: starting afresh")
            ckpt.unlink()
            res = R.run(pk, cfg, checkpoint=ckpt, progress=False, meta=meta, hook=hook)
    res.attrs["wall_seconds"] = hook.spent()
    # the hash of the packing file the samples come from (the main packings, or the
    # extras: pk_all holds both when extra jobs are planned)
    n_main = len(recipe.phis) * samples_per_phi
    own = (range(n_main, pk_all.n_samples) if job.packing_set == "extra"
           else range(min(n_main, pk_all.n_samples)))
    res.attrs["packings_hash"] = packing_hash(pk_all.select(list(own)))
    R.write_run(path, res)
    for p in (ckpt, hook.wall):
        if p.exists():
            os.unlink(p)
    return float(res.attrs["wall_seconds"])


def _flushing(log):
    """``log`` that accepts ``flush=`` (print does; a test's lambda may not)."""
    def f(msg, flush=False):
        try:
            log(msg, flush=flush)
        except TypeError:
            log(msg)
    return f


def _same(stored, want: dict) -> bool:
    """Stored JSON attribute (read back as a dict or a string) equals ``want``."""
    if isinstance(stored, str):
        try:
            stored = json.loads(stored)
        except ValueError:
            return False
    return stored == json.loads(json.dumps(want))


def cached(job: Job, recipe: Recipe, out: Path) -> bool:
    from jamshear.io import FileFormatError, open_h5, read_attrs

    path = out / "runs" / f"{job.name}.h5"
    if not path.exists():
        return False
    try:
        with open_h5(path, kind="run") as f:
            return _same(read_attrs(f).get("reproduce_key"), job.key(recipe))
    except FileFormatError:
        return False


class Run:
    """A finished run, read with :func:`jamshear.read_run`: ``data`` is the file's
    ``{dataset name: array}``, ``attrs`` its attributes, ``result`` the RunResult."""

    def __init__(self, path, job: Job, result=None, packing_index=None):
        from jamshear.result import read_run

        self.path, self.job = Path(path), job
        self.result = read_run(path) if result is None else result
        self.data = self.result.data
        self.attrs = self.result.attrs
        self.phi_nominal = np.asarray(self.attrs["phi_nominal"], float)
        # index of each sample's packing in the joined packings of its N (packing_indices)
        self.packing_index = None if packing_index is None else np.asarray(packing_index, int)
        self._theory = None

    @classmethod
    def joined(cls, runs: list["Run"]) -> "Run":
        """Several runs of one kind (same N, ω, n_c: e.g. the medium scale's sweep in five
        files) as one, samples in the order given (:func:`jamshear.result.concat`)."""
        if len(runs) == 1:
            return runs[0]
        from jamshear.result import concat

        j0 = runs[0].job
        if any((r.job.N, r.job.omega, r.job.cycles) != (j0.N, j0.omega, j0.cycles)
               for r in runs):
            raise ParameterError("runs of one kind to join differ in N, omega or cycles: "
                                 + ", ".join(r.job.name for r in runs))
        res = concat([r.result for r in runs])
        attrs = dict(res.attrs)
        attrs["phi_nominal"] = [float(p) for r in runs for p in r.phi_nominal]
        job = dataclasses.replace(j0, kinds=list(j0.kinds),
                                  groups=[g for r in runs for g in r.job.groups])
        pi = (None if any(r.packing_index is None for r in runs)
              else np.concatenate([r.packing_index for r in runs]))
        return cls(runs[0].path, job, res.replace(attrs=attrs), pi)

    def idx(self, phi, gamma0, absorbing_only=False):
        sel = (np.isclose(self.phi_nominal, phi) & np.isclose(self.data["gamma0"], gamma0,
                                                              rtol=1e-9, atol=0))
        if absorbing_only:
            sel &= self.data["absorbing"].astype(bool)
        return np.flatnonzero(sel)

    def read(self, name, sample):
        return np.asarray(self.data[name][sample])

    @property
    def theory(self) -> dict:
        """G'_T1..4, G'_T, G''_T1..2, G''_T per sample (Eqs. 14, 15)."""
        if self._theory is None:
            import jax.numpy as jnp

            from jamshear.analysis import theory as T

            d = self.data
            R, a, b = (jnp.asarray(d[f"fourier/{x}"]) for x in "Rab")
            t = T.theory_moduli(R, a[:, 0], b[:, 0], jnp.asarray(d["diameters"]),
                                jnp.asarray(d["box_size"]), jnp.asarray(d["gamma0"]),
                                float(self.attrs.get("k", 1.0)))
            self._theory = {f: np.asarray(v) for f, v in t._asdict().items()}
        return self._theory


def resolve_figures(figures) -> list[str]:
    if figures is None or figures == "all":
        return list(FIGURES)
    out = []
    for f in ([figures] if isinstance(figures, str) else figures):
        for part in str(f).split(","):
            part = part.strip()
            if not part:
                continue
            hits = [n for n in FIGURES if n == part or n.split("_")[0] == part]
            if not hits:
                raise ParameterError(f"figures={part!r} is not one of {list(FIGURES)} "
                                     "(or a prefix like fig2, figS_ncc)")
            out += [h for h in hits if h not in out]
    return out


def runs_attr(out: Path, job: Job, name: str):
    from jamshear.io import open_h5, read_attrs

    with open_h5(out / "runs" / f"{job.name}.h5", kind="run") as f:
        return read_attrs(f).get(name, float("nan"))
