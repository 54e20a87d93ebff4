"""The host driver of a run: the loop between jitted chunks (docs/architecture.md, "driver").

Python runs only here, between chunks of :mod:`jamshear.engine`: chunk boundaries,
status flags (NaN/inf, pair-list overflow: re-allocate and redo the chunk), cycle-end
bookkeeping (moduli of the cycle, stroboscopic positions, energies), trajectory samples
in the last cycles, the run hook, progress, SIGINT/SIGTERM and checkpoints. Chunk
boundaries are a fixed function of the schedule, so a resumed run performs exactly the
same floating-point operations as an uninterrupted one (bit-identical results).
"""

from __future__ import annotations

import contextlib
import signal
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jamshear import accumulate as A
from jamshear import engine as EN
from jamshear import pairs as P
from jamshear import runfile as RF
from jamshear.checks import ParameterError
from jamshear.dynamics.overdamped import ListParams, System
from jamshear.io import Packings, load_checkpoint, save_checkpoint
from jamshear.protocol import Oscillation, oscillation


class Interrupted(Exception):
    """The run was stopped by SIGINT/SIGTERM after writing a checkpoint."""

    def __init__(self, message: str, signum: int):
        super().__init__(message)
        self.signum = signum


class RunFault(RuntimeError):
    """The dynamics blew up (NaN/inf); the last good checkpoint is kept."""


class Final(NamedTuple):
    """What the loop leaves for the result assembly."""

    state: Any  # the stepper state at the end, leading axis S
    acc: A.Accumulators
    tracker: RF.Tracker
    system: System
    osc: Oscillation
    lp: ListParams  # the pair-list parameters at the end (capacity may have grown)


# ------------------------------------------------------------------ the schedule


def boundaries(n_step: int, chunk: int, record: bool, phases: int) -> list[int]:
    """Chunk end offsets within a cycle (deterministic: resume relies on it)."""
    ends = set(range(chunk, n_step, chunk))
    if record:
        ends |= {int(round(m * n_step / phases)) for m in range(1, phases)}
    ends.add(n_step)
    return sorted(e for e in ends if 0 < e <= n_step)


def record_offsets(n_step: int, phases: int) -> np.ndarray:
    """Step offsets of the ``phases`` recorded phases of a cycle."""
    return np.array([int(round(m * n_step / phases)) for m in range(phases)])


# ------------------------------------------------------------------ host services


@contextlib.contextmanager
def stop_on_signals():
    """Within the block SIGINT/SIGTERM only set ``stop["signal"]``; the loop stops at
    the next chunk end (after a checkpoint). Off the main thread nothing is installed."""
    stop = {"signal": None}

    def handler(signum, _frame):
        stop["signal"] = signum

    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handler)
        except ValueError:  # not the main thread
            pass
    try:
        yield stop
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


@contextlib.contextmanager
def progress_bar(enabled: bool, total: int, initial: int, cycles: int):
    """A tqdm bar over the steps of the run (None when disabled)."""
    bar = None
    if enabled:
        from tqdm import tqdm

        bar = tqdm(total=total, initial=initial, unit="step", unit_scale=True,
                   dynamic_ncols=True, desc=f"cycles 0/{cycles}")
    try:
        yield bar
    finally:
        if bar is not None:
            bar.close()


class Checkpointer:
    """Atomic checkpoints (:func:`jamshear.io.save_checkpoint`) every ``interval``
    seconds, at every cycle end past it, at the end and on a signal; none without a path.
    ``save`` is the writer (tests replace it to inject faults)."""

    def __init__(self, path, interval: float, phash: str, cfg_json: dict,
                 save: Callable = save_checkpoint):
        self.path, self.interval, self.phash, self.cfg_json = path, interval, phash, cfg_json
        self._save = save
        self.last = time.time()

    def save(self, run: "_Loop", cycle: int, offset: int) -> None:
        if self.path is None:
            return
        self._save(self.path, RF.pack(run.state, run.acc, run.tracker), {
            "packing_hash": self.phash, "config": self.cfg_json,
            "capacity": run.lp.capacity, "cycle": cycle, "offset": offset,
            "time": time.time()})

    def due(self) -> bool:
        return self.path is not None and time.time() - self.last > self.interval

    def save_if_due(self, run: "_Loop", cycle: int, offset: int, force: bool = False):
        if self.path is not None and (force or self.due()):
            self.save(run, cycle, offset)
            self.last = time.time()


def load_resume(path, phash: str, cfg_json: dict):
    """``(arrays, meta)`` of the checkpoint at ``path``, refused unless it was made from
    the same packings and parameters."""
    if path is None or not Path(path).exists():
        raise ParameterError(f"--resume given but no checkpoint at {path!s}")
    arrays, meta = load_checkpoint(path)
    if meta["packing_hash"] != phash:
        raise ParameterError("resume: the checkpoint was made from a different packing file")
    if meta["config"] != cfg_json:
        diff = {k: (meta["config"].get(k), v) for k, v in cfg_json.items()
                if meta["config"].get(k) != v}
        raise ParameterError(f"resume: parameters differ from the checkpoint: {diff}")
    return arrays, meta


# ------------------------------------------------------------------ the loop


class _Loop:
    """State of one run between chunks; each method is one step of the host loop."""

    def __init__(self, packings: Packings, config, *, mesh, capacity, hook, make_chunk,
                 has_checkpoint: bool):
        self.config, self.mesh, self.hook, self.make_chunk = config, mesh, hook, make_chunk
        self.has_checkpoint = has_checkpoint
        S, N = packings.n_samples, packings.n_particles
        self.N = N
        self.osc = oscillation(config.omega, config.dt, config.cycles)
        self.n_step, self.dt_eff = self.osc.steps_per_cycle, self.osc.dt_eff
        self.system = System(
            jnp.asarray(packings.box_size), jnp.asarray(packings.diameters),
            jnp.asarray(config.gamma0), jnp.full((S,), config.k), jnp.full((S,), config.zeta))
        self.r_cut = float(np.max(packings.diameters))
        self.s0 = jnp.asarray(packings.positions / packings.box_size[:, None, None])
        self.rec_first = config.cycles - config.record_cycles
        self.capacity = capacity or P.suggest_capacity(P.count_candidates(
            self.s0, self.system.L, 0.0, self.r_cut + config.skin, self.system.diameters,
            config.skin), **EN.LIST_HEADROOM)
        self._compiled: dict[tuple, Any] = {}
        self.wall_mark = time.perf_counter()  # the last cycle end seen by the hook (wall_s)

    # -- start

    def init_state(self, lp: ListParams):
        return EN.chunk_stepper(self.n_step, self.dt_eff, lp, self.config).init(
            self.s0, self.system)

    def start_fresh(self):
        c = self.config
        S = self.s0.shape[0]
        self.lp = ListParams(self.r_cut, c.skin, self.capacity)
        self.state = self.init_state(self.lp)
        while bool(np.any(np.asarray(self.state.pairs.overflow))):  # a given capacity
            # too small for the packings: the start's list (phase 0's record, the first
            # energies) must hold every pair too, as every chunk's does
            self.grow_list(self.state.pairs.count)
            self.state = self.init_state(self.lp)
        self.acc = A.init(S, self.N, self.lp.capacity, c.K)
        self.tracker = RF.Tracker(S, self.N, c.K, c.cycles, c.record_cycles, c.record_phases)
        self.tracker.strobe[:, 0] = np.asarray(self.system.L)[:, None, None] * np.asarray(self.s0)
        self.tracker.potential[:, 0] = np.asarray(EN.cycle_end_energy(self.state, self.system))
        self.tracker.kinetic[:, 0] = 0.0  # every run starts from rest
        self.cycle, self.offset = 0, 0
        if self.hook is not None:
            self.hook.frame_at(0, 0, self.state, self.system, self.n_step)

    def start_from(self, arrays, meta):
        self.lp = ListParams(self.r_cut, self.config.skin, int(meta["capacity"]))
        state_cls = type(jax.eval_shape(lambda: self.init_state(self.lp)))
        self.state, self.acc, self.tracker = RF.unpack(arrays, state_cls)
        self.cycle, self.offset = int(meta["cycle"]), int(meta["offset"])

    def chunk_steps(self) -> int:
        """Grid steps per chunk: the run's ``chunk_steps``, else :func:`engine.auto_chunk`
        for its stepper (adaptive steppers take longer chunks)."""
        adaptive = EN.chunk_stepper(self.n_step, self.dt_eff, self.lp, self.config).adaptive
        return self.config.chunk_steps or EN.auto_chunk(self.s0.shape[0], self.N, adaptive)

    # -- compiled pieces, one per list size

    def observe(self, state):
        key = (self.lp, "observe")
        if key not in self._compiled:
            self._compiled[key] = EN.make_observe(self.n_step, self.dt_eff, self.lp,
                                                  self.config)
        return self._compiled[key](state, self.system)

    def chunk_fn(self, measure: bool):
        key = (self.lp, measure)
        if key not in self._compiled:
            self._compiled[key] = self.make_chunk(self.n_step, self.dt_eff, self.lp,
                                                  self.config, measure, self.mesh)
        return self._compiled[key]

    def grow_list(self, counts) -> None:
        """A larger pair capacity after an overflow (``counts``: the candidate pairs the
        builds found, per sample): the head-room rule, and at least 256 more slots."""
        counts = np.asarray(jax.device_get(counts))
        self.lp = self.lp._replace(capacity=max(
            P.suggest_capacity(counts, **EN.LIST_HEADROOM), self.lp.capacity + 256))

    # -- one chunk

    def launch(self, state, acc, nsteps: int, measure: bool):
        """Dispatch one chunk of ``nsteps`` grid steps from ``(state, acc)``; returns its
        ``(state, acc, finite, overflow)`` without waiting for them (JAX's asynchronous
        dispatch)."""
        return self.chunk_fn(measure)(state, acc, self.system, nsteps)

    def advance_to(self, end: int, measure: bool, first=None) -> bool:
        """Advance to offset ``end`` of the cycle (``first``: the chunk's outputs if it
        was launched already, :meth:`launch`); on a pair-list overflow re-allocate and
        redo the chunk (no pair is ever dropped); raise :class:`RunFault` on a
        non-finite state. Returns False when the chunk was redone (work launched from
        its first outputs is void)."""
        before = (self.state, self.acc)
        if first is None:
            first = self.launch(*before, end - self.offset, measure)
        redone = False
        while True:
            state, acc, finite, overflow = first
            if not bool(overflow):
                break
            redone = True
            self.grow_list(state.pairs.count)
            before = EN.reallocate(*before, self.system, self.lp, self.n_step)
            first = self.launch(*before, end - self.offset, measure)
        if not bool(finite):
            raise RunFault(self._fault_message(end))
        self.state, self.acc, self.offset = state, acc, end
        return not redone

    def _fault_message(self, end: int) -> str:
        euler = self.config.integrator == "euler"
        return (f"non-finite positions in cycle {self.cycle + 1} before step "
                f"{self.cycle * self.n_step + end}: the dynamics blew up ("
                + ("try a smaller dt" if euler else
                   "the adaptive step size collapsed or the state is not finite") + ")"
                + ("; the last good checkpoint is kept" if self.has_checkpoint else ""))

    # -- records

    def record_launch(self, state):
        """Dispatch the values of a recorded phase at ``state`` (not waited for)."""
        sigma, contact, fresh, _ = self.observe(state)
        return EN.record_values(state, self.system, sigma, contact, fresh, self.n_step)

    def record(self, m: int, values=None) -> None:
        """Keep recorded phase ``m`` of the current recorded cycle (``values``: from
        :meth:`record_launch` at the current state, if launched already)."""
        r_tilde, sigma, z, theta = jax.device_get(
            self.record_launch(self.state) if values is None else values)
        t = self.tracker
        j = (self.cycle - self.rec_first) * self.config.record_phases + m
        t.traj[:, j] = r_tilde
        t.traj_sigma[:, j] = sigma
        t.traj_theta[j] = theta
        t.contact_z[:, j] = z

    def start_cycle(self, measure: bool, record: bool) -> None:
        """At offset 0: open the measured cycle's sums, record phase 0."""
        if self.offset != 0:
            return
        if measure:
            _, contact, fresh, _ = self.observe(self.state)
            self.state = self.state._replace(pairs=fresh)  # what the next step would build
            r_tilde = np.asarray(self.system.L)[:, None, None] * np.asarray(self.state.s)
            self.acc = A.start_measurement(self.acc, r_tilde, contact)
        if record:
            self.record(0)

    def close_cycle(self, measure: bool) -> None:
        """Cycle end (γ = 0): moduli of the cycle, strobe, energies; the measured
        cycle closes its contact loop, the others reset their stress sums."""
        c, t, st, sy, acc = self.cycle, self.tracker, self.state, self.system, self.acc
        Gn, Gppn = EN.cycle_moduli(acc, sy.gamma0, self.n_step)
        t.G_cycle[:, c] = np.asarray(Gn)
        t.Gpp_cycle[:, c] = np.asarray(Gppn)
        t.strobe[:, c + 1] = np.asarray(sy.L)[:, None, None] * np.asarray(st.s)
        t.energy_flow[:, c] = np.asarray(acc.sum_diag)
        t.potential[:, c + 1] = np.asarray(EN.cycle_end_energy(st, sy))
        # what the next step sees: its contacts on the list it would use (``fresh``)
        _, contact, fresh, diag = self.observe(st)
        t.kinetic[:, c + 1] = np.asarray(diag)[:, 2]
        if measure:
            # close the loop: the end state is the start of the next period
            self.acc = EN.close_contact_loop(acc, st.pairs, fresh, contact, self.N)
            self.state = st._replace(pairs=fresh)
        else:
            self.acc = A.reset_stress(acc)
        if self.hook is not None:
            now = time.perf_counter()
            self.hook.cycle_end(c + 1, {
                "G_storage": Gn[:, 0], "G_loss": Gppn[:, 0],
                "contacts": np.sum(np.asarray(contact), axis=-1),
                "dr": np.mean(np.linalg.norm(t.strobe[:, c + 1] - t.strobe[:, c], axis=-1),
                              axis=-1),
                "wall_s": now - self.wall_mark})
            self.wall_mark = now

    # -- the cycle

    def run_cycle(self, ckpt: Checkpointer, stop: dict, bar) -> None:
        cfg, n_step = self.config, self.n_step
        measure = self.cycle == cfg.cycles - 1
        record = self.cycle >= self.rec_first
        rec_off = (record_offsets(n_step, cfg.record_phases) if record
                   else np.array([], int)).tolist()
        self.start_cycle(measure, record)
        ends = boundaries(n_step, self.chunk_steps(), record, cfg.record_phases)
        if self.hook is not None:  # stop where the hook wants a frame
            ends = sorted(set(ends) | {o for o in self.hook.frame_offsets(self.cycle) if o > 0})
        # Pipelined: a chunk's successor in the cycle (and the values of its recorded
        # phase) are dispatched from its outputs before the host waits for its flags,
        # so the device runs the next chunk while the host checks and stores this one
        # (the host's work per chunk end is ~3 ms, 512 of them in the recorded cycles of
        # a default run). The same programs on the same inputs: the same bits; after an
        # overflow (the chunk redone with a larger list) what was dispatched is dropped.
        ends = [e for e in ends if e > self.offset]
        ahead = None
        for i, end in enumerate(ends):
            out = (ahead if ahead is not None
                   else self.launch(self.state, self.acc, end - self.offset, measure))
            rec = (self.record_launch(out[0])
                   if record and end < n_step and end in rec_off else None)
            ahead = (self.launch(out[0], out[1], ends[i + 1] - end, measure)
                     if i + 1 < len(ends) else None)
            if not self.advance_to(end, measure, first=out):  # redone: drop what was
                ahead = None  # dispatched from its first outputs
                if rec is not None:
                    rec = self.record_launch(self.state)
            if bar is not None:
                bar.update(end - (bar.n - self.cycle * n_step))
            if rec is not None:
                self.record(rec_off.index(end), rec)
            if self.hook is not None:  # a cycle's end is offset 0 of the next cycle
                self.hook.frame_at(*((self.cycle, end) if end < n_step else (self.cycle + 1, 0)),
                                   self.state, self.system, n_step)
            if stop["signal"] is not None:
                ckpt.save(self, self.cycle, end)
                raise Interrupted(f"stopped by signal {stop['signal']} in cycle "
                                  f"{self.cycle + 1}; resume with the same command and "
                                  "--resume", int(stop["signal"]))
            ckpt.save_if_due(self, self.cycle, end)
        self.close_cycle(measure)
        self.cycle, self.offset = self.cycle + 1, 0
        if bar is not None:
            bar.set_description(f"cycles {self.cycle}/{cfg.cycles}")
        ckpt.save_if_due(self, self.cycle, 0, force=self.cycle == cfg.cycles)


def drive(packings: Packings, config, *, phash: str, cfg_json: dict, checkpoint=None,
          resume: bool = False, checkpoint_interval: float = 300.0, progress: bool = True,
          capacity: int | None = None, mesh=None, hook=None,
          make_chunk: Callable = EN.make_chunk,
          save: Callable = save_checkpoint) -> Final:
    """Run ``config.cycles`` cycles of the oscillatory schedule on ``packings`` in chunks.

    Args:
      packings: S packings at γ = 0; config: a validated ``RunConfig``.
      phash, cfg_json: the packing hash and the JSON form of the parameters, written to
        and checked against the checkpoint.
      checkpoint, resume, checkpoint_interval, progress, capacity, mesh, hook: as in
        :func:`jamshear.oscillatory.run`.
      make_chunk, save: the chunk factory (:func:`jamshear.engine.make_chunk`) and the
        checkpoint writer; the protocol passes its own so that tests can replace them.
    Returns:
      :class:`Final`: the end state, accumulators and per-cycle records.
    """
    loop = _Loop(packings, config, mesh=mesh, capacity=capacity, hook=hook,
                 make_chunk=make_chunk, has_checkpoint=checkpoint is not None)
    if resume:
        loop.start_from(*load_resume(checkpoint, phash, cfg_json))
    else:
        loop.start_fresh()
    ckpt = Checkpointer(checkpoint, checkpoint_interval, phash, cfg_json, save)
    total = config.cycles * loop.n_step
    with stop_on_signals() as stop, progress_bar(
            progress, total, loop.cycle * loop.n_step + loop.offset, config.cycles) as bar:
        while loop.cycle < config.cycles:
            loop.run_cycle(ckpt, stop, bar)
    return Final(loop.state, loop.acc, loop.tracker, loop.system, loop.osc, loop.lp)
