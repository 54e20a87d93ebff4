"""HDF5 files, atomic writes and checkpoints (docs/file-format.md).

Every file jamshear writes goes to a temporary file in the target directory, is flushed
and fsync-ed, and is then renamed over the target (``os.replace`` is atomic on POSIX):
a crash or a full disk never leaves a half-written file at the target and never destroys
the previous version. Every file carries ``schema_version`` and ``kind`` attributes,
checked on reading, and (files up to 1 GiB of data) every numeric array a Fletcher-32
checksum, so a damaged file fails to read instead of giving wrong numbers.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, NamedTuple

import h5py
import numpy as np

SCHEMA_VERSION = 1


class FileFormatError(ValueError):
    """A file is missing, unreadable, truncated, of another kind or another version."""


def _version() -> str:
    from jamshear import __version__

    return __version__


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path next to ``path``; on success rename it over ``path``.

    On any exception the temporary file is removed and ``path`` is left untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        # mkstemp makes the file 0600; the target gets the usual mode (0666 & ~umask).
        os.chmod(tmp, 0o666 & ~_umask())
        yield Path(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        with contextlib.suppress(OSError):
            dfd = os.open(path.parent, os.O_RDONLY)
            os.fsync(dfd)
            os.close(dfd)
    except BaseException as e:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(e, OSError) and not str(e).startswith("cannot write"):
            raise OSError(e.errno, f"cannot write {str(path)!r}: "
                          f"{e.strerror or e}") from e  # name the target, keep errno
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def stale_temporaries(path) -> list[Path]:
    """Temporary files :func:`atomic_path` left next to ``path`` (only a process killed
    with SIGKILL, or a machine crash, leaves them; the target itself is always whole)."""
    path = Path(path)
    return sorted(path.parent.glob(f".{path.name}.*.tmp"))


_PROVENANCE: dict[str, Any] = {}


def set_provenance(**attrs) -> None:
    """Attributes recorded in every file written from now on in this process (the
    command line sets ``command``, the command as typed, while a command runs); a value
    of None removes the attribute."""
    _PROVENANCE.update(attrs)
    for k in [k for k, v in _PROVENANCE.items() if v is None]:
        del _PROVENANCE[k]


def provenance() -> dict[str, Any]:
    """What every file records about its making: ``jax_version`` and ``device_kind``
    (e.g. ``cpu``, ``NVIDIA H100 80GB HBM3``) once JAX runs in this process, and the
    attributes of :func:`set_provenance`. Never starts JAX itself."""
    import sys

    out = dict(_PROVENANCE)
    jax = sys.modules.get("jax")
    if jax is not None:
        out["jax_version"] = jax.__version__
        from jamshear.checks import jax_backends_started

        with contextlib.suppress(Exception):
            if jax_backends_started():
                out["device_kind"] = jax.devices()[0].device_kind
    return out


# ---------------------------------------------------------------- output locks


class OutputBusy(FileFormatError):
    """Another live process is writing this output (its lock file names the PID)."""


def lock_path(path) -> Path:
    """The lock file beside ``path``: ``NAME.lock`` in the same directory."""
    path = Path(path)
    return path.parent / f"{path.name}.lock"


@contextlib.contextmanager
def output_lock(path, option: str = "--out"):
    """Hold an exclusive lock on ``path`` while a process writes it.

    The lock is ``fcntl.flock`` on :func:`lock_path` (the file holds the owner's PID, for
    the message): the kernel releases it when the owner exits, however it exits, so the
    lock of a dead process (SIGKILL, crash) is taken over at once. Raises
    :class:`OutputBusy` naming the file and the PID when another live process holds it.
    The lock file is removed on release. On systems without ``fcntl`` this does nothing.
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    lp = lock_path(path)
    lp.parent.mkdir(parents=True, exist_ok=True)
    while True:
        fd = os.open(lp, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = ""
            with contextlib.suppress(OSError, ValueError, IndexError):
                pid = os.pread(fd, 32, 0).decode().split()[0]
            os.close(fd)
            owner = f"process {pid}" if pid else "another process"
            raise OutputBusy(
                f"{option}={str(path)!r} is being written by {owner} (lock "
                f"{str(lp)!r}); wait for it to finish or choose another {option}") from None
        # the file may have been unlinked by its previous owner between open and flock
        try:
            same = os.fstat(fd).st_ino == os.stat(lp).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    try:
        with contextlib.suppress(OSError):  # the PID is for messages only (full disk)
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lp)
        os.close(fd)  # releases the lock


def _set_attrs(obj, attrs: dict[str, Any]) -> None:
    for key, val in attrs.items():
        if val is None:
            continue
        if isinstance(val, (dict, list, tuple)) and not (
            isinstance(val, (list, tuple)) and all(isinstance(v, (int, float)) for v in val)
        ):
            val = json.dumps(val)
        obj.attrs[key] = val


IN_MEMORY_LIMIT = 1 << 30  # bytes of data up to which a file is built in memory first


def write_h5(
    path, datasets: dict[str, np.ndarray], attrs: dict[str, Any], kind: str,
    units: dict[str, str] | None = None,
) -> None:
    """Atomically write ``datasets`` (names may contain ``/`` groups) and ``attrs``.

    Files with up to :data:`IN_MEMORY_LIMIT` bytes of data are built in memory with a
    Fletcher-32 checksum on every array (a damaged block then fails to read instead of
    giving wrong numbers) and written out by plain file I/O: HDF5 itself never meets a
    full disk, which for chunked datasets can crash the process (h5py 3, observed).
    Larger files are written directly, unchunked, without checksums. A failed write
    raises ``OSError`` naming ``path``; no partial file or temporary is left behind."""
    units = units or {}
    arrays = {name: np.asarray(arr) for name, arr in datasets.items()}
    in_memory = sum(a.nbytes for a in arrays.values()) <= IN_MEMORY_LIMIT

    def fill(target):
        with h5py.File(target, "w") as f:
            f.attrs["kind"] = kind
            f.attrs["schema_version"] = SCHEMA_VERSION
            f.attrs["jamshear_version"] = _version()
            _set_attrs(f, {**provenance(), **attrs})
            for name, arr in arrays.items():
                checked = in_memory and arr.ndim > 0 and arr.size > 0 and arr.dtype.kind in "biuf"
                ds = f.create_dataset(name, data=arr, fletcher32=checked)
                if name in units:
                    ds.attrs["units"] = units[name]

    with atomic_path(path) as tmp:
        if in_memory:
            import io as io_

            buf = io_.BytesIO()
            fill(buf)
            with open(tmp, "wb") as out:
                out.write(buf.getbuffer())
        else:
            try:
                fill(tmp)
            except (OSError, RuntimeError) as e:
                code = getattr(e, "errno", None) or 5  # EIO
                raise OSError(code, f"cannot write {str(path)!r}: {os.strerror(code)}") from None
        # (an OSError of the plain write is renamed by atomic_path)


def open_h5(path, kind: str | None = None, mode: str = "r") -> h5py.File:
    """Open a jamshear HDF5 file, checking that it exists, is readable, is of ``kind``
    and of this schema version. Raises :class:`FileFormatError` with the path named."""
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"file not found: {str(path)!r}")
    try:
        f = h5py.File(path, mode)
    except (OSError, RuntimeError, ValueError) as e:
        raise FileFormatError(
            f"cannot read {str(path)!r} as HDF5 (truncated or corrupt?): {e}"
        ) from None
    try:
        try:
            got_kind = f.attrs.get("kind")
            version = f.attrs.get("schema_version")
        except (OSError, RuntimeError, KeyError) as e:
            raise FileFormatError(f"cannot read the attributes of {str(path)!r} "
                                  f"(truncated or corrupt?): {e}") from None
        if isinstance(got_kind, bytes):
            got_kind = got_kind.decode()
        if version is None or got_kind is None:
            raise FileFormatError(f"{str(path)!r} is not a jamshear file (no schema_version)")
        if not isinstance(version, (int, np.integer)) or int(version) != SCHEMA_VERSION:
            shown = version.item() if isinstance(version, np.generic) else version
            raise FileFormatError(
                f"{str(path)!r} has schema_version={shown!r}, this jamshear reads "
                f"version {SCHEMA_VERSION}"
            )
        if kind is not None and str(got_kind) != kind:
            raise FileFormatError(f"{str(path)!r} is a {got_kind!s} file, expected {kind}")
    except BaseException:
        f.close()
        raise
    return f


def read_attrs(f: h5py.File) -> dict[str, Any]:
    out = {}
    for k, v in f.attrs.items():
        if isinstance(v, bytes):
            v = v.decode()
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, str) and v[:1] in "[{":
            with contextlib.suppress(ValueError):
                v = json.loads(v)
        out[k] = v
    return out


# ---------------------------------------------------------------- packings


class Packings(NamedTuple):
    """A batch of S relaxed packings at γ = 0 (all arrays float64)."""

    positions: np.ndarray  # (S, N, 2) real coordinates in [0, L)² [d0]
    diameters: np.ndarray  # (S, N) [d0]
    box_size: np.ndarray  # (S,) L [d0]
    phi: np.ndarray  # (S,) packing fraction

    @property
    def n_samples(self) -> int:
        return self.positions.shape[0]

    @property
    def n_particles(self) -> int:
        return self.positions.shape[1]

    def select(self, idx) -> "Packings":
        idx = np.asarray(idx)
        return Packings(*(np.asarray(a)[idx] for a in self))


def _packing_units():
    from jamshear import schema

    return schema.units("packings")


def write_packings(path, packings: Packings, extra: dict[str, np.ndarray], attrs: dict) -> None:
    """Write S packings and ``extra`` per-sample datasets (names and units:
    jamshear/schema.py ``PACKING``; a name outside it gets ``units="unknown"``)."""
    data = dict(zip(Packings._fields, packings))
    data.update(extra)
    known = _packing_units()
    write_h5(path, data, attrs, kind="packings",
             units={name: known.get(name, "unknown") for name in data})


def read_packings(path) -> tuple[Packings, dict[str, Any]]:
    """Read a packing file; returns ``(Packings, attrs)``."""
    with open_h5(path, kind="packings") as f:
        try:
            pk = Packings(*(np.asarray(f[name][()], dtype=np.float64) for name in Packings._fields))
        except KeyError as e:
            raise FileFormatError(f"{str(path)!r} lacks dataset {e}") from None
        except (OSError, RuntimeError, ValueError, TypeError) as e:  # damaged data blocks
            raise FileFormatError(f"cannot read the datasets of {str(path)!r} "
                                  f"(truncated or corrupt?): {e}") from None
        attrs = read_attrs(f)
    s, n, d = pk.positions.shape if pk.positions.ndim == 3 else (0, 0, 0)
    if (pk.positions.ndim != 3 or d != 2 or pk.diameters.shape != (s, n)
            or pk.box_size.shape != (s,) or pk.phi.shape != (s,)):
        raise FileFormatError(f"{str(path)!r}: inconsistent dataset shapes")
    if s == 0 or n == 0:
        raise FileFormatError(f"{str(path)!r} holds no packing (S={s}, N={n})")
    if not all(np.all(np.isfinite(a)) for a in pk):
        raise FileFormatError(f"{str(path)!r} holds non-finite positions, diameters or boxes")
    if np.any(pk.diameters <= 0) or np.any(pk.box_size <= 0):
        raise FileFormatError(f"{str(path)!r} holds non-positive diameters or box sizes")
    return pk, attrs


def packing_hash(packings: Packings) -> str:
    """SHA-256 of the packing arrays: identifies the exact input of a run."""
    h = hashlib.sha256()
    for a in packings:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------- checkpoints


CHECKPOINT_KIND = "checkpoint"


def save_checkpoint(path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Atomically write a checkpoint (``.npz`` of arrays plus a JSON ``meta`` entry that
    also carries ``kind="checkpoint"`` and ``schema_version``, checked on loading)."""
    payload = {k: np.asarray(v) for k, v in arrays.items()}
    meta = {**provenance(), **meta, "kind": CHECKPOINT_KIND,
            "schema_version": SCHEMA_VERSION}
    payload["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **payload)


def load_checkpoint(path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    path = Path(path)
    if not path.exists():
        raise FileFormatError(f"checkpoint not found: {str(path)!r}")
    import zipfile

    if path.is_file() and not zipfile.is_zipfile(path):
        raise FileFormatError(f"{str(path)!r} is not a jamshear checkpoint (not an .npz "
                              "archive; truncated?)")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(arrays.pop("__meta__").tobytes().decode())
    except Exception as e:  # zipfile / JSON / OS errors, no meta: all mean unusable
        raise FileFormatError(f"cannot read checkpoint {str(path)!r} "
                              f"(truncated or corrupt?): {e!r}") from None
    if not isinstance(meta, dict) or meta.get("kind") != CHECKPOINT_KIND:
        raise FileFormatError(f"{str(path)!r} is not a jamshear checkpoint")
    if meta.get("schema_version") != SCHEMA_VERSION:
        raise FileFormatError(
            f"checkpoint {str(path)!r} has schema_version={meta.get('schema_version')}, "
            f"this jamshear reads version {SCHEMA_VERSION}")
    return arrays, meta


def write_json(path, obj) -> None:
    with atomic_path(path) as tmp:
        Path(tmp).write_text(json.dumps(obj, indent=2))


