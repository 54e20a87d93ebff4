"""Tolerances used across the test-suite, in one place, each with its reason.

float64 has ε ≈ 2.2e-16. A quantity summed over O(N) pair terms (N ≤ 1000) in a different
order carries ~N ε ≈ 1e-13 relative round-off; the constants leave about a decade of
margin over what is expected, no more, so that a real error (a missing pair, a wrong
sign, a factor) cannot hide below them. Physics tolerances that belong to one test (an
O(Δt) difference, a start-up transient) stay in that test with their reason.
"""

# --- round-off: the same float64 quantity by two code paths ---------------------------
# One or two roundings of an exact expression (φ, L, z from counts, a copy).
EXACT_REL = 1e-15
# A few operations, or an exact identity evaluated once more (a sum of a handful of terms).
FEW_OPS_REL = 1e-14
# Batched / vmapped against one sample at a time: the same operations, only XLA's fusion
# and summation order differ.
BATCHED_REL = 1e-13
BATCHED_ABS = 1e-14
# A sum of O(100) O(1) terms against its closed form (a discrete orthogonality), absolute.
SUM_ABS = 1e-14
# A difference of two nearly equal O(1) values against a formula for it, relative to the
# difference (the cancellation costs a decade or two over one rounding).
DIFFERENCE_REL = 1e-13
# Two code paths for one pair sum (different order, formula or layout), relative, and
# absolute for O(1) quantities in d0, k d0 or k units (forces at equilibrium, zero sums).
ROUNDOFF_REL = 1e-12
ROUNDOFF_ABS = 1e-12
# Positions of |r| ~ L ≈ 10–30 d0 after a few operations (round-off × L).
POSITION_ABS = 1e-11

# --- derivatives -----------------------------------------------------------------------
# Autodiff identities (σ = ∂U/∂γ / L², Born = ∂²U/∂γ² / L²): exact up to round-off.
AUTODIFF_REL = 1e-10
# Finite differences of forces (central, h = 1e-6 d0): truncation + round-off.
FD_FORCE_ABS = 1e-7

# --- against the independent reference (tests/data/reference/) -------------------------
# Static quantities against the independent reference code (same formulae, float64).
REFERENCE_STATIC_REL = 1e-9
