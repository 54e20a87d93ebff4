"""Analysis of runs: moduli, Fourier trajectories, theory, states, contacts, LAOS.

Pure JAX functions of arrays (jit / vmap-able), written for one sample with leading
batch axes allowed. See docs/analysis.md for formulae and the ``analysis/`` datasets.
"""

from jamshear.analysis.contacts import n_cc, update_toggles, z_of_theta
from jamshear.analysis.fourier import (
    coefficients,
    coefficients_from_sums,
    magnitudes,
    reconstruct,
)
from jamshear.analysis.laos import Chebyshev, Lissajous, chebyshev, lissajous, measures
from jamshear.analysis.moduli import (
    ensemble_mean,
    harmonics,
    harmonics_from_sums,
    higher_harmonic_ratio,
    phase_grid,
    projection_sums,
    stress_from_harmonics,
)
from jamshear.analysis.states import D_C, displacements, dr_series, state, yield_bracket
from jamshear.analysis.theory import (
    TheoryModuli,
    centre_pairs,
    pair_contributions,
    reconstructed_moduli,
    stress_along,
    theory_moduli,
)

__all__ = [
    "Chebyshev", "Lissajous", "chebyshev", "lissajous", "measures",
    "D_C", "TheoryModuli", "centre_pairs", "coefficients", "coefficients_from_sums",
    "displacements", "dr_series", "ensemble_mean", "harmonics", "harmonics_from_sums",
    "higher_harmonic_ratio", "magnitudes", "n_cc", "pair_contributions", "phase_grid",
    "projection_sums", "reconstruct", "reconstructed_moduli", "state", "stress_along",
    "stress_from_harmonics", "theory_moduli", "update_toggles", "yield_bracket",
    "z_of_theta",
]
