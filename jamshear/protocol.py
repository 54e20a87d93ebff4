"""Oscillatory strain schedule and step counts (docs/model.md §4).

``γ(θ) = γ0 sin θ``, ``θ = ω t``. One cycle is ``2π/(ω Δt)`` steps, which is not an
integer, so a cycle uses ``n_step = ceil(2π/(ω Δt))`` steps of ``Δt_eff = 2π/(ω n_step)``
(≤ the requested Δt). The phase of step ``n`` is computed from the integer step count,
``θ_n = 2π (n mod n_step)/n_step``, so cycles are exactly periodic however long the run.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from jamshear.checks import ParameterError, check_range
from jamshear.space import MAX_ABS_STRAIN


class Oscillation(NamedTuple):
    """Strain schedule shared by a batch (ω and Δt are common; γ0 is per sample)."""

    omega: float  # angular frequency [1/τ0]
    dt: float  # requested time step [τ0]
    steps_per_cycle: int  # n_step = ceil(2π/(ω dt))
    dt_eff: float  # 2π/(ω n_step) [τ0]
    cycles: int  # n_c


def steps_per_cycle(omega: float, dt: float) -> int:
    """``ceil(2π/(ω Δt))``."""
    return int(math.ceil(2.0 * math.pi / (omega * dt) - 1e-9))


def oscillation(omega: float, dt: float = 0.05, cycles: int = 20,
                max_steps_per_cycle: int = 2**31 - 1) -> Oscillation:
    """Validated schedule; raises :class:`~jamshear.checks.ParameterError`."""
    omega = check_range("omega", omega, 0.0, None, lo_open=True)
    dt = check_range("dt", dt, 0.0, None, lo_open=True)
    cycles = check_range("cycles", cycles, 1, None, integer=True)
    n = steps_per_cycle(omega, dt)
    if n > max_steps_per_cycle:
        raise ParameterError(
            f"omega={omega:g} with dt={dt:g} needs {n} steps per cycle, more than "
            f"{max_steps_per_cycle}; raise omega or dt"
        )
    if n < 8:
        raise ParameterError(
            f"omega={omega:g} with dt={dt:g} gives only {n} steps per cycle (need ≥ 8): "
            "lower omega or dt"
        )
    return Oscillation(omega, dt, n, 2.0 * math.pi / (omega * n), cycles)


def check_gamma0(gamma0, positive: bool = False) -> None:
    """The one γ0 check: every amplitude in ``[0, 1/2]`` (``positive``: in ``(0, 1/2]``,
    e.g. for AQS moduli), since a tilted box equals Lees–Edwards only while |γ| ≤ 1/2;
    raises :class:`~jamshear.checks.ParameterError`."""
    for g in np.atleast_1d(np.asarray(gamma0, float)).tolist():  # host values
        check_range(
            "gamma0", g, 0.0, MAX_ABS_STRAIN, lo_open=positive,
            hint="a tilted box equals Lees–Edwards only while |γ| ≤ 1/2"
            + ("; AQS moduli need γ0 > 0" if positive else ""),
        )


def phase(step, n_step: int, half: bool = False):
    """``θ_n = 2π (n mod n_step)/n_step`` from the integer step count (``half``: the
    mid-step phase ``θ_{n+½} = 2π ((n mod n_step) + ½)/n_step``)."""
    m = jnp.mod(step, n_step)
    if half:
        m = m + 0.5
    return (2.0 * jnp.pi / n_step) * m


def strain(step, n_step: int, gamma0, half: bool = False):
    """``γ_n = γ0 sin θ_n`` (``half``: ``γ_{n+½}``), shape of ``gamma0``."""
    return jnp.asarray(gamma0) * jnp.sin(phase(step, n_step, half))


def strain_increment(step, n_step: int, gamma0):
    """``Δγ_n = γ0 (sin θ_{n+1} − sin θ_n)``, the strain change of step n."""
    return jnp.asarray(gamma0) * (jnp.sin(phase(step + 1, n_step)) - jnp.sin(phase(step, n_step)))


def strain_rate(step, n_step: int, gamma0, omega: float):
    """``γ̇_n = γ0 ω cos θ_n`` [1/τ0]."""
    return jnp.asarray(gamma0) * omega * jnp.cos(phase(step, n_step))
