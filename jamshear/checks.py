"""Input validation shared by the public constructors and the command line.

Every check raises :class:`ParameterError` whose message names the parameter, the value
given and the allowed range, e.g. ``phi=1.2 is outside (0, 1)``.
"""

from __future__ import annotations

import math

import jax


class ParameterError(ValueError):
    """A user-supplied parameter is outside its allowed range."""


def _num(x) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _fmt(lo, hi, lo_open, hi_open):
    left = "(" if lo_open or lo is None else "["
    right = ")" if hi_open or hi is None else "]"
    lo_s = "-inf" if lo is None else _num(lo)
    hi_s = "inf" if hi is None else _num(hi)
    return f"{left}{lo_s}, {hi_s}{right}"


def check_range(name: str, value, lo=None, hi=None, *, lo_open=False, hi_open=False,
                integer=False, hint: str = ""):
    """Return ``value`` if it is a finite number in the given interval, else raise."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}={value!r} is not a number") from None
    if integer and (not math.isfinite(v) or v != int(v)):
        raise ParameterError(f"{name}={value!r} must be an integer in "
                             f"{_fmt(lo, hi, lo_open, hi_open)}")
    bad = not math.isfinite(v)
    if lo is not None:
        bad |= v <= lo if lo_open else v < lo
    if hi is not None:
        bad |= v >= hi if hi_open else v > hi
    if bad:
        msg = f"{name}={value!r} is outside {_fmt(lo, hi, lo_open, hi_open)}"
        raise ParameterError(msg + (f": {hint}" if hint else ""))
    return int(v) if integer else v


def check_n_particles(n) -> int:
    n = check_range("N", n, 2, None, integer=True)
    if n % 2:
        raise ParameterError(f"N={n} must be an even integer in [2, inf) "
                             "(half large, half small disks)")
    return n


def require_x64(allow_float32: bool = False) -> None:
    """jamshear keeps its state in float64 (docs/model.md §12); refuse silently-float32 setups.

    The library never flips ``jax_enable_x64`` itself: call
    ``jax.config.update("jax_enable_x64", True)`` (or :func:`jamshear.enable_x64`)
    before creating arrays, or pass ``allow_float32=True`` to accept float32 knowingly.
    """
    if not allow_float32 and not jax.config.jax_enable_x64:
        raise ParameterError(
            "float64 is off (jax_enable_x64=False): jamshear needs float64 state. Call "
            "jax.config.update('jax_enable_x64', True) or jamshear.enable_x64() first, "
            "or pass allow_float32=True to run in float32 on purpose."
        )


def jax_backends_started() -> bool:
    """Whether JAX's backends (and so its device count) are fixed in this process.

    JAX has no public query for this, so it is asked through the public option
    ``jax_num_cpu_devices``: changing it is refused (``RuntimeError``) once a backend
    runs; before that the probe changes it and puts the old value back. JAX is not
    started by the probe, and a process that never imported JAX answers False.
    """
    import sys

    if "jax" not in sys.modules:
        return False
    old = jax.config.jax_num_cpu_devices
    try:
        jax.config.update("jax_num_cpu_devices", old + 1 if old > 0 else 1)
    except RuntimeError:
        return True
    jax.config.update("jax_num_cpu_devices", old)
    return False
