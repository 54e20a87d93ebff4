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
* **vmap**: plain ``jax.vmap``: the minimisers and the analysis where they are
  defined, and the engine's step order (:func:`vmap_samples`), where the rules below
  keep the rebuild a branch and the pair pass's scatter in the map or flat layout.

Which one a run uses is decided by the engine (:mod:`jamshear.engine`): the step order
(:func:`default_order`) and the pair pass's batch mode (:func:`default_mode`) follow the
device platform. The steppers are written for one sample; the engine runs them over a
batch with :func:`map_samples` (each sample through a chunk in turn) or
:func:`vmap_samples` (``jax.vmap``: the batch one step at a time). Two per-sample
operations need their own rule under ``vmap``, and they get it here:

* :func:`cond`, a branch of one sample (a pair-list rebuild), which plain ``vmap``
  turns into a select that runs the branch for every sample at every step;
* :func:`per_sample`, a function with a scatter (the pair pass), which runs as a ``map``
  or ``flat`` batch (:func:`default_mode`) instead of a batched scatter.

Both rules are ``jax.custom_batching.custom_vmap``: without ``vmap`` the function
itself is traced (the same program as before the rule). A ``custom_vmap`` cannot be
transposed, so each rule sits inside a ``jax.custom_jvp`` whose tangents go through the
plain function: ``jax.grad`` and ``jax.jvp`` work through both. The tangents get the
plain batching (``vmap`` of ``fn``: a batched scatter; both branches of :func:`cond`,
selected); the primal values keep the rules.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
from jax.custom_batching import custom_vmap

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
    return _over_batch(jax.lax.map, fn, args, batch)


def vmap_over_batch(fn, args, batch: tuple):
    """:func:`map_over_batch` with ``jax.vmap`` instead of ``lax.map``: the samples all
    at once, with the rules of :func:`cond` and :func:`per_sample` inside ``fn``."""
    return _over_batch(lambda f, x: jax.vmap(f)(x), fn, args, batch)


def _over_batch(mapper, fn, args, batch: tuple):
    if not batch:
        return fn(args)
    nb = math.prod(batch)
    flat = jax.tree.map(lambda x: x.reshape((nb,) + x.shape[len(batch):]), args)
    out = mapper(fn, flat)
    return jax.tree.map(lambda x: x.reshape(batch + x.shape[1:]), out)


def _broadcast(tree, batched, n: int):
    """Leaves of ``tree`` whose flag in ``batched`` is false broadcast to a leading ``n``."""
    return jax.tree.map(lambda x, b: x if b else jnp.broadcast_to(x, (n,) + jnp.shape(x)),
                        tree, batched)


def _all_batched(tree):
    return jax.tree.map(lambda _: True, tree)


def cond(pred, true_fn, false_fn, operand):
    """``lax.cond(pred, true_fn, false_fn, operand)`` of one sample that stays a branch
    over a batch.

    Plain ``vmap`` of ``lax.cond`` with a per-sample ``pred`` evaluates both branches
    for every sample (a select). Under ``vmap`` this one takes ``true_fn`` only when some
    sample needs it, and then only for those samples, one after the other::

        cond(any(pred), map(lambda b: cond(pred[b], true_fn, false_fn, operand[b])),
             vmap(false_fn))

    (a pair-list rebuild: ~5 ms at N = 1000, needed by a sample every few hundred steps).
    ``true_fn`` and ``false_fn`` take and return pytrees of one sample's arrays and must
    not close over traced values: everything they read goes through ``operand``.
    """

    @custom_vmap
    def branch(pred, operand):
        return jax.lax.cond(pred, true_fn, false_fn, operand)

    @branch.def_vmap
    def rule(axis_size, in_batched, pred, operand):
        pred_b, op_b = in_batched
        operand = _broadcast(operand, op_b, axis_size)
        if not pred_b:
            out = jax.lax.cond(pred, jax.vmap(true_fn), jax.vmap(false_fn), operand)
        else:
            def some(op):
                return jax.lax.map(lambda a: jax.lax.cond(a[0], true_fn, false_fn, a[1]),
                                   (pred, op))
            out = jax.lax.cond(jnp.any(pred), some, jax.vmap(false_fn), operand)
        return out, _all_batched(out)

    @jax.custom_jvp
    def differentiable(pred, operand):
        return branch(pred, operand)

    @differentiable.defjvp
    def jvp(primals, tangents):
        # A custom_vmap cannot be transposed, so the tangents are both branches' tangents,
        # selected by pred (what vmap of lax.cond computes; a lax.cond here fails to
        # transpose under vmap in jax 0.10). The primal keeps the branch.
        pred, operand = primals
        t_true = jax.jvp(true_fn, (operand,), (tangents[1],))[1]
        t_false = jax.jvp(false_fn, (operand,), (tangents[1],))[1]
        pick = lambda a, b: a if a.dtype == jax.dtypes.float0 else jnp.where(pred, a, b)
        return branch(pred, operand), jax.tree.map(pick, t_true, t_false)

    return differentiable(pred, operand)


def per_sample(fn, flat=None, mode: str | None = None):
    """``fn`` of one sample (no batch axis in its arguments) with the batch rule of
    :func:`default_mode` (or ``mode``): under ``vmap`` the samples run one after the
    other (``"map"``: ``lax.map`` of ``fn``) or all at once through ``flat`` (``"flat"``:
    the same arguments with a leading batch axis B, returning ``fn``'s outputs with one;
    e.g. one system of B·N particles with :func:`offset_indices`). ``fn`` must not close
    over traced values. A batch of one calls ``fn`` on the sample itself."""

    @custom_vmap
    def g(*args):
        return fn(*args)

    @g.def_vmap
    def rule(axis_size, in_batched, *args):
        args = _broadcast(args, tuple(in_batched), axis_size)
        how = check_mode(mode)
        if axis_size == 1:
            out = jax.tree.map(lambda x: x[None], fn(*jax.tree.map(lambda x: x[0], args)))
        elif how == "flat" and flat is not None:
            out = flat(*args)
        else:
            out = jax.lax.map(lambda a: fn(*a), args)
        return out, _all_batched(out)

    @jax.custom_jvp
    def differentiable(*args):
        return g(*args)

    # reverse mode cannot transpose a custom_vmap: the tangents go through fn itself
    differentiable.defjvp(lambda primals, tangents: jax.jvp(fn, primals, tangents))
    return differentiable


def vmap_samples(fn, tree):
    """``fn`` of one sample over the samples of ``tree`` (leading axis B) with
    ``jax.vmap``: the batch advances together (one step of every sample, then the next),
    with the rules of :func:`cond` and :func:`per_sample` inside. Arguments and results
    as for :func:`map_samples`."""
    return _over_samples(lambda one, xs: jax.vmap(one)(xs), fn, tree)


def map_samples(fn, tree):
    """``fn`` of one sample over the samples of ``tree`` (leading axis B), one after the
    other (``lax.map``), for the engine's chunk (:func:`jamshear.engine.make_chunk`).

    Leaves of ``tree`` without a sample axis (scalars such as a global step count) are
    shared, not mapped. ``fn(one) -> (out, extra)``: the leaves of ``out`` line up with
    the first leaves of ``tree`` (e.g. ``tree = (state, acc, system)``, ``out = (state,
    acc)``); an output leaf whose input was shared comes back unmapped (sample 0's).
    Returns ``(out, extra)``, ``extra`` with a leading sample axis. A batch of one calls
    ``fn`` on the sample itself (no loop around it).
    """
    return _over_samples(jax.lax.map, fn, tree, one_direct=True)


def _over_samples(mapper, fn, tree, one_direct=False):
    """``mapper(one, xs)`` (``lax.map`` or ``vmap``) of ``fn`` over the batched leaves
    ``xs`` of ``tree``, the shared leaves closed over; ``one_direct``: a batch of one calls
    ``fn`` on the sample itself."""
    leaves, treedef = jax.tree.flatten(tree)
    batched = [jnp.ndim(x) > 0 for x in leaves]
    out_def = []

    def one(xs):
        it = iter(xs)
        full = [next(it) if b else x for x, b in zip(leaves, batched)]
        out, extra = fn(jax.tree.unflatten(treedef, full))
        out, d = jax.tree.flatten(out)
        out_def.append(d)
        return out, extra

    xs = [x for x, b in zip(leaves, batched) if b]
    if one_direct and xs and xs[0].shape[0] == 1:
        out, extra = one([x[0] for x in xs])
        out = [x[None] if b else x for x, b in zip(out, batched[:len(out)])]
        return jax.tree.unflatten(out_def[0], out), jax.tree.map(lambda x: x[None], extra)
    out, extra = mapper(one, xs)
    out = [x if b else x[0] for x, b in zip(out, batched[:len(out)])]
    return jax.tree.unflatten(out_def[0], out), extra


def offset_indices(idx, n: int):
    """Particle indices ``idx (B, P)`` of B samples of n particles each, as indices into
    one flat system of ``B n`` particles: ``idx[b] + b n``, flattened to ``(B P,)``."""
    nb = idx.shape[0]
    return (idx + (jnp.arange(nb, dtype=idx.dtype) * n)[:, None]).reshape(-1)
