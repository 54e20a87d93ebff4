"""jamshear: jammed athermal disks under oscillatory shear, in JAX.

Precision is explicit: jamshear never changes JAX's global flags on import. Call
:func:`enable_x64` (or ``jax.config.update("jax_enable_x64", True)``) before creating
arrays; public constructors refuse float32 state unless asked for it.

Public API (imported lazily, so ``import jamshear`` stays cheap):

- packings: :func:`prepare`, :func:`relax`, :func:`read_packings`, :func:`write_packings`,
  :class:`Packings`
- runs: :func:`make_config`, :func:`run`, :func:`write_run`, :func:`run_aqs`
- physics on arrays: modules :mod:`jamshear.space`, :mod:`jamshear.pairs`,
  :mod:`jamshear.energy`, :mod:`jamshear.dynamics`, :mod:`jamshear.analysis`
  (moduli, fourier, theory, states, contacts, laos, linear)
- figures: :mod:`jamshear.plot`
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "prepare": ("jamshear.packing", "prepare"),
    "relax": ("jamshear.packing", "relax"),
    "read_packings": ("jamshear.io", "read_packings"),
    "write_packings": ("jamshear.io", "write_packings"),
    "Packings": ("jamshear.io", "Packings"),
    "make_config": ("jamshear.oscillatory", "make_config"),
    "run": ("jamshear.oscillatory", "run"),
    "write_run": ("jamshear.oscillatory", "write_run"),
    "run_aqs": ("jamshear.aqs", "run_aqs"),
}


def enable_x64() -> None:
    """Turn on float64 in JAX (``jax_enable_x64``), which jamshear requires."""
    import jax

    jax.config.update("jax_enable_x64", True)


def __getattr__(name):
    if name in _LAZY:
        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(mod), attr)
    raise AttributeError(f"module 'jamshear' has no attribute {name!r}")


__all__ = ["__version__", "enable_x64", *_LAZY]
