"""GSD trajectories written during a run (``jamshear run --dump FILE.gsd``), for OVITO,
VMD or HOOMD-blue's own tools.

One file per sample, ``FILE.s0003.gsd`` for sample 3 of the run file: OVITO and VMD play
a file as one system's time series, and the samples of a batch are unrelated packings
(other boxes, other γ0), so frames of several samples in one file would make the
animation jump between systems. Each frame holds, in HOOMD's conventions:

- ``configuration.box = [L, L, 1, γ, 0, 0]``: the sheared (tilted) cell of the
  Lees–Edwards boundary, tilt factor ``xy = γ(t) = γ0 sin ωt`` (docs/model.md §1);
- ``particles.position`` (N, 3), float32: real positions ``B(γ)(s − ½)`` of the
  fractional coordinates ``s`` wrapped into [0, 1)², i.e. inside the tilted box centred
  on the origin, z = 0 [d0];
- ``particles.diameter`` (N,) [d0], ``particles.types = ["A", "B"]`` (A: the large
  disks, d0; B: the small ones, d0/1.4), ``particles.typeid``;
- ``configuration.step``: the time step t/Δt since the start of the run (the global step
  count of the schedule), ``configuration.dimensions = 2``; ``log/jamshear/gamma`` the
  strain and ``log/jamshear/cycle_phase`` (cycle, phase index) of the frame.

Frames are taken every ``every`` cycles (at cycle ends, γ = 0, and at the start) or every
``every`` phases of the run's ``record_phases`` grid (phase m of a cycle is step offset
``round(m n_step / record_phases)``, the grid of the recorded trajectory). Every frame is
flushed to disk before the run's next checkpoint; on ``--resume`` the frames after the
checkpoint's step (written by the interrupted process after its last checkpoint) are
dropped, so an interrupted and resumed run leaves the same files as an uninterrupted one.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np

from jamshear.checks import ParameterError, check_range

UNITS = ("cycles", "phases")


def _gsd():
    try:
        import gsd.hoomd
    except ImportError:
        raise ParameterError("--dump needs the `gsd` package: pip install gsd (or "
                             "pip install 'jamshear[export]')") from None
    return gsd.hoomd


def sample_paths(path, n_samples: int) -> list[Path]:
    """``FILE.gsd`` → ``[FILE.s0000.gsd, FILE.s0001.gsd, ...]`` (one per sample)."""
    p = Path(path)
    stem = p.name[:-4] if p.name.endswith(".gsd") else p.name
    return [p.with_name(f"{stem}.s{b:04d}.gsd") for b in range(n_samples)]


def lab_positions(s, L, gamma):
    """HOOMD positions ``B(γ)(wrap(s) − ½)`` (N, 3) float32 of fractional ``s`` (N, 2)."""
    c = np.mod(np.asarray(s, np.float64), 1.0) - 0.5
    pos = np.zeros((c.shape[0], 3), np.float32)
    pos[:, 0] = L * (c[:, 0] + gamma * c[:, 1])
    pos[:, 1] = L * c[:, 1]
    return pos


class GSDDump:
    """A run hook (:func:`jamshear.run` ``hook=``) writing GSD frames of every sample.

    Args:
      path: ``FILE.gsd``; the samples go to :func:`sample_paths`.
      diameters: (S, N) [d0].
      n_step: steps per cycle; cycles: cycles of the run; phases: the run's
        ``record_phases`` (the phase grid of ``unit="phases"``).
      every, unit: a frame every ``every`` cycles or phases.
      resume_step: on resume, the checkpoint's global step: frames after it are dropped
        and the files are continued; None starts new files.
      overwrite: replace existing files (else they are refused when not resuming).
    """

    def __init__(self, path, diameters, *, n_step: int, cycles: int, phases: int,
                 every: int = 1, unit: str = "cycles", resume_step: int | None = None,
                 overwrite: bool = False):
        self.hoomd = _gsd()
        check_range("dump_every", every, 1, None, integer=True)
        if unit not in UNITS:
            raise ParameterError(f"dump_unit={unit!r} is not one of {list(UNITS)}")
        self.diameters = np.asarray(diameters, np.float64)
        S = self.diameters.shape[0]
        self.paths = sample_paths(path, S)
        self.n_step, self.cycles, self.phases = int(n_step), int(cycles), int(phases)
        self.every, self.unit = int(every), unit
        self.grid = [int(round(m * n_step / phases)) for m in range(phases)]
        big = self.diameters >= self.diameters.max(axis=1, keepdims=True) - 1e-12
        self.typeid = np.where(big, 0, 1).astype(np.uint32)
        if resume_step is None:
            existing = [str(p) for p in self.paths if p.exists()]
            if existing and not overwrite:
                raise ParameterError(
                    f"--dump: {existing[0]!r} exists ({len(existing)} of {S} files); give "
                    "--overwrite to replace them, or --resume to continue them")
            for p in self.paths:
                with contextlib.suppress(FileNotFoundError):
                    p.unlink()
        else:
            for p in self.paths:
                self._truncate(p, resume_step)
        self.files = [self.hoomd.open(str(p), "a") for p in self.paths]

    def _truncate(self, p: Path, step: int) -> None:
        """Keep the frames of ``p`` up to global step ``step`` (atomic rewrite)."""
        from jamshear.io import atomic_path

        if not p.exists():
            raise ParameterError(f"--dump with --resume: {str(p)!r} is missing (the "
                                 "frames before the checkpoint are lost); start again "
                                 "without --resume, or drop --dump")
        try:
            with self.hoomd.open(str(p), "r") as f:
                keep = [f[i] for i in range(len(f)) if int(f[i].configuration.step) <= step]
                n = len(f)
        except Exception as e:  # a damaged file: refuse rather than continue wrongly
            raise ParameterError(f"--dump with --resume: cannot read {str(p)!r}: {e}") from None
        if len(keep) == n:
            return
        with atomic_path(p) as tmp:
            with self.hoomd.open(str(tmp), "w") as out:
                for fr in keep:
                    out.append(fr)

    # ------------------------------------------------------------- the run hook

    def frame_offsets(self, cycle: int) -> set[int]:
        if cycle > self.cycles:
            return set()
        if self.unit == "cycles":
            return {0} if cycle % self.every == 0 else set()
        ms = range(1 if cycle == self.cycles else self.phases)  # the end: phase 0 only
        return {self.grid[m] for m in ms if (cycle * self.phases + m) % self.every == 0}

    def frame(self, cycle, offset, s, L, gamma) -> None:
        m = self.grid.index(offset) if offset in self.grid else -1
        step = cycle * self.n_step + offset
        for b, f in enumerate(self.files):
            fr = self.hoomd.Frame()
            fr.configuration.step = step
            fr.configuration.dimensions = 2
            fr.configuration.box = [L[b], L[b], 1.0, gamma[b], 0.0, 0.0]
            fr.particles.N = s.shape[1]
            fr.particles.types = ["A", "B"]
            fr.particles.typeid = self.typeid[b]
            fr.particles.position = lab_positions(s[b], L[b], gamma[b])
            fr.particles.diameter = self.diameters[b].astype(np.float32)
            fr.log["jamshear/gamma"] = np.array([gamma[b]], np.float64)
            fr.log["jamshear/cycle_phase"] = np.array([cycle, m], np.int64)
            f.append(fr)
            f.flush()  # on disk before the checkpoint that may follow

    def close(self) -> None:
        for f in self.files:
            with contextlib.suppress(Exception):
                f.close()
        self.files = []
