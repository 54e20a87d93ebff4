"""jamshear: jammed athermal disks under oscillatory shear, in JAX.

Precision is explicit: jamshear never changes JAX's global flags on import. Call
:func:`enable_x64` (or ``jax.config.update("jax_enable_x64", True)``) before creating
arrays; public constructors refuse float32 state unless asked for it.
"""

__version__ = "0.1.0"


def enable_x64() -> None:
    """Turn on float64 in JAX (``jax_enable_x64``), which jamshear requires."""
    import jax

    jax.config.update("jax_enable_x64", True)


__all__ = ["__version__", "enable_x64"]
