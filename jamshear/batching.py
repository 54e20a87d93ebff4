"""How a function of one sample runs over a batch of samples: the three mechanisms the
package uses, in one place (docs/architecture.md, "batching").

Samples never interact, so every per-sample function can run over a batch in any of
these ways and give the same numbers (to round-off in the summation order):

* **map** (:func:`map_over_batch`, :func:`map_samples`): the samples one after the other
  (``lax.map``). Each sample's data stay in cache; measured fastest on CPU (pair pass at
  N = 1000, B = 8: 24.2 against 28.8 µs per sample flat; benchmarks/README.md).
* **flat** (:func:`offset_indices`): the batch as one system of ``B·N`` particles,
  particle indices of sample ``b`` offset by ``b N``, so XLA sees one large gather and
  one scatter (what an accelerator wants; measured faster than ``vmap`` of a scatter on
  CPU for the plain energy path).
* **vmap**: for functions without scatters (minimisers, the analysis), plain
  ``jax.vmap`` where they are defined.

Which one a run uses is decided by the engine (:mod:`jamshear.engine`): the step order
(:func:`default_order`) and the pair pass's batch mode (:func:`default_mode`) follow the
device platform. The lower layers (pairs, energy, steppers) take a batch and
call these helpers; none of them chooses a mechanism on its own.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp

MODES = ("map", "flat")


def default_mode(platform: str | None = None) -> str:
    """Batch mode of the pair pass: ``"map"`` on CPU (measured), ``"flat"`` on any other
    platform (reasoned: no accelerator was lent to this project yet)."""
    platform = platform or jax.default_backend()
    return "map" if platform == "cpu" else "flat"


def check_mode(mode: str | None, platform: str | None = None) -> str:
    """``mode`` checked against :data:`MODES` (``None``: :func:`default_mode`)."""
    if mode is None:
        return default_mode(platform)
    if mode not in MODES:
        raise ValueError(f"batch_mode={mode!r} is not one of {list(MODES)}")
    return mode


def default_order(mesh=None) -> str:
    """Step order of a chunk: ``"samples"`` (each sample through the whole chunk in turn)
    on CPU devices pinned to one thread (``intra_op_parallelism_threads=1`` in
    ``XLA_FLAGS``), else ``"steps"`` (the whole batch one step at a time); see
    :func:`jamshear.engine.make_chunk`."""
    platform = mesh.devices.flat[0].platform if mesh is not None else jax.default_backend()
    one_thread = "intra_op_parallelism_threads=1" in os.environ.get("XLA_FLAGS", "")
    return "samples" if platform == "cpu" and one_thread else "steps"


def map_over_batch(fn, args, batch: tuple):
    """``fn`` of one sample applied to each sample of ``args`` in turn (``lax.map``).

    Args:
      fn: pytree of one sample's arrays → pytree of arrays.
      args: pytree whose leaves all carry the leading batch axes ``batch``.
      batch: the batch shape (``()``: ``fn(args)`` itself).
    Returns ``fn``'s outputs with the leading axes ``batch`` put back.
    """
    if not batch:
        return fn(args)
    nb = math.prod(batch)
    flat = jax.tree.map(lambda x: x.reshape((nb,) + x.shape[len(batch):]), args)
    out = jax.lax.map(fn, flat)
    return jax.tree.map(lambda x: x.reshape(batch + x.shape[1:]), out)


def map_samples(fn, tree, keep_axis: bool = False):
    """``fn`` over the samples of ``tree`` (leading axis B), one after the other
    (``lax.map``), for the engine's chunk (:func:`jamshear.engine.make_chunk`).

    Leaves of ``tree`` without a sample axis (scalars such as a global step count) are
    shared, not mapped. ``fn(one) -> (out, extra)``: the leaves of ``out`` line up with
    the first leaves of ``tree`` (e.g. ``tree = (state, acc, system)``, ``out = (state,
    acc)``); an output leaf whose input was shared comes back unmapped (sample 0's).
    ``keep_axis``: each sample reaches ``fn`` with a batch axis of length 1 (functions
    written for a batch) and loses it on the way out. Returns ``(out, extra)``, ``extra``
    with a leading sample axis.
    """
    leaves, treedef = jax.tree.flatten(tree)
    batched = [jnp.ndim(x) > 0 for x in leaves]
    out_def = []

    def one(xs):
        it = iter(xs)
        full = [(next(it)[None] if keep_axis else next(it)) if b else x
                for x, b in zip(leaves, batched)]
        out, extra = fn(jax.tree.unflatten(treedef, full))
        out, d = jax.tree.flatten(out)
        out_def.append(d)
        if keep_axis:
            out = [x[0] if jnp.ndim(x) > 0 else x for x in out]
        return out, extra

    out, extra = jax.lax.map(one, [x for x, b in zip(leaves, batched) if b])
    out = [x if b else x[0] for x, b in zip(out, batched[:len(out)])]
    return jax.tree.unflatten(out_def[0], out), extra


def offset_indices(idx, n: int):
    """Particle indices ``idx (B, P)`` of B samples of n particles each, as indices into
    one flat system of ``B n`` particles: ``idx[b] + b n``, flattened to ``(B P,)``."""
    nb = idx.shape[0]
    return (idx + (jnp.arange(nb, dtype=idx.dtype) * n)[:, None]).reshape(-1)
