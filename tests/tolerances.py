"""Tolerances used across the test-suite, in one place, each with its reason."""

# Autodiff identities (σ = ∂U/∂γ / L², Born = ∂²U/∂γ² / L²): exact up to round-off.
AUTODIFF_REL = 1e-10
# Finite differences of forces (central, h = 1e-6 d0): truncation + round-off.
FD_FORCE_ABS = 1e-7
# Static quantities against the independent reference code (same formulae, float64).
REFERENCE_STATIC_REL = 1e-9
