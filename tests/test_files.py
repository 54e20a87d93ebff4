"""File integrity (issue 9 §2): schema_version and kind on every file kind, refusal of
other versions and damaged files, and no half-written file ever at a target path."""

import errno
import os
import subprocess

import h5py
import numpy as np
import pytest

from jamshear import io as jio
from jamshear import oscillatory as R
from jamshear.io import (SCHEMA_VERSION, FileFormatError, Packings, atomic_path,
                         load_checkpoint, open_h5, read_packings, save_checkpoint,
                         stale_temporaries, write_h5, write_packings)


def _packings(S=2, N=8, seed=0):
    rng = np.random.default_rng(seed)
    diam = np.tile(np.r_[np.ones(N // 2), np.full(N // 2, 1 / 1.4)], (S, 1))
    return Packings(rng.uniform(0, 3, (S, N, 2)), diam, np.full(S, 3.0), np.full(S, 0.5))


def _result(S=2, N=8, K=3, C=2):
    """A RunResult with the required datasets (arbitrary numbers; only the file matters)."""
    from jamshear.result import RunResult

    pk = _packings(S, N)
    z = np.zeros
    return RunResult.from_data({
        "G_storage": np.ones(S), "G_loss": z(S), "G_storage_n": z((S, K)),
        "G_loss_n": z((S, K)), "strobe_positions": z((S, C + 1, N, 2)),
        "fourier/R": pk.positions, "fourier/a": z((S, K, N, 2)), "fourier/b": z((S, K, N, 2)),
        "N_cc": z(S, np.int64), "diameters": pk.diameters, "box_size": pk.box_size,
        "phi": pk.phi, "gamma0": np.full(S, 0.01)}, {"omega": 1.0})


def test_every_file_kind_carries_kind_and_schema_version(tmp_path):
    write_packings(tmp_path / "p.h5", _packings(), {"z": np.zeros(2)}, {"N": 8})
    R.write_run(tmp_path / "r.h5", _result())
    save_checkpoint(tmp_path / "c.ckpt", {"x": np.arange(3)}, {"cycle": 1})
    for name, kind in (("p.h5", "packings"), ("r.h5", "run")):
        with h5py.File(tmp_path / name, "r") as f:
            assert f.attrs["kind"] == kind
            assert f.attrs["schema_version"] == SCHEMA_VERSION
            assert isinstance(f.attrs["jamshear_version"], str)
        open_h5(tmp_path / name, kind=kind).close()
    with np.load(tmp_path / "c.ckpt") as z:  # the meta entry is plain JSON bytes
        import json

        meta = json.loads(z["__meta__"].tobytes())
    assert meta["kind"] == "checkpoint" and meta["schema_version"] == SCHEMA_VERSION
    arrays, meta2 = load_checkpoint(tmp_path / "c.ckpt")
    assert meta2["cycle"] == 1 and np.array_equal(arrays["x"], np.arange(3))


@pytest.mark.parametrize("version, shown", [(SCHEMA_VERSION + 1, "schema_version=2"),
                                            (0, "schema_version=0"),
                                            ("1", "schema_version='1'")])
def test_other_schema_version_is_refused(version, shown, tmp_path):
    path = tmp_path / "p.h5"
    write_packings(path, _packings(), {}, {})
    with h5py.File(path, "a") as f:
        f.attrs["schema_version"] = version
    with pytest.raises(FileFormatError) as e:
        read_packings(path)
    assert str(path) in str(e.value) and shown in str(e.value)
    assert f"reads version {SCHEMA_VERSION}" in str(e.value)


def test_checkpoint_of_other_version_or_kind_is_refused(tmp_path):
    path = tmp_path / "c.ckpt"
    save_checkpoint(path, {"x": np.zeros(2)}, {"schema_version": 7, "kind": "x"})
    assert load_checkpoint(path)[1]["schema_version"] == SCHEMA_VERSION  # its own wins
    import json

    meta = json.dumps({"schema_version": 2, "kind": "checkpoint"}).encode()
    with open(path, "wb") as f:
        np.savez(f, __meta__=np.frombuffer(meta, np.uint8))
    with pytest.raises(FileFormatError, match=r"schema_version=2.*reads version 1"):
        load_checkpoint(path)
    with open(path, "wb") as f:
        np.savez(f, x=np.zeros(2))  # an .npz that is not ours
    with pytest.raises(FileFormatError, match="c.ckpt"):
        load_checkpoint(path)


def test_bit_rot_in_a_dataset_is_detected(tmp_path):
    """Fletcher-32 on every array: one flipped byte in the positions block is an error on
    reading, not a silently different packing."""
    path = tmp_path / "p.h5"
    pk = _packings()
    write_packings(path, pk, {}, {})
    with h5py.File(path, "r") as f:
        ds = f["positions"]
        assert ds.fletcher32
        off = ds.id.get_chunk_info(0).byte_offset
    data = bytearray(path.read_bytes())
    data[off + 3] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(FileFormatError, match="truncated or corrupt"):
        read_packings(path)


def test_packing_file_with_impossible_values_is_refused(tmp_path):
    for field, value, needle in [("positions", np.nan, "non-finite"),
                                 ("box_size", 0.0, "non-positive"),
                                 ("diameters", -1.0, "non-positive")]:
        pk = _packings()
        getattr(pk, field)[0] = value
        path = tmp_path / f"{field}.h5"
        write_packings(path, pk, {}, {})
        with pytest.raises(FileFormatError, match=needle):
            read_packings(path)


def _boom_after(n_ok, exc):
    """A create_dataset that writes n_ok datasets, then fails mid-file."""
    real = h5py.Group.create_dataset
    calls = []

    def create(self, *a, **k):
        calls.append(1)
        if len(calls) > n_ok:
            raise exc
        return real(self, *a, **k)
    return create


@pytest.mark.parametrize("exc", [OSError(errno.ENOSPC, "No space left on device"),
                                 KeyboardInterrupt()], ids=["ENOSPC", "Ctrl-C"])
def test_failed_write_keeps_previous_file_and_leaves_no_temporary(exc, tmp_path, monkeypatch):
    path = tmp_path / "p.h5"
    write_packings(path, _packings(seed=1), {}, {"note": "previous"})
    before = path.read_bytes()
    monkeypatch.setattr(h5py.Group, "create_dataset", _boom_after(2, exc))
    with pytest.raises(type(exc)) as e:
        write_packings(path, _packings(seed=2), {}, {"note": "new"})
    monkeypatch.undo()
    if isinstance(exc, OSError):
        assert e.value.errno == errno.ENOSPC and str(path) in str(e.value)
    assert path.read_bytes() == before
    assert stale_temporaries(path) == [] and sorted(os.listdir(tmp_path)) == ["p.h5"]
    assert read_packings(path)[1]["note"] == "previous"


def test_failed_write_of_a_new_file_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(h5py.Group, "create_dataset", _boom_after(0, OSError(errno.EIO, "EIO")))
    with pytest.raises(OSError):
        write_packings(tmp_path / "new.h5", _packings(), {}, {})
    assert os.listdir(tmp_path) == []


def test_real_full_disk(tmp_path):
    """A 64 KiB tmpfs: HDF5 and checkpoint writes that do not fit fail with ENOSPC,
    cleanly (h5py alone segfaults on a full disk with chunked datasets), and the files
    already there are intact."""
    mnt = tmp_path / "tmpfs"
    mnt.mkdir()
    proc = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)],
                          capture_output=True)
    if proc.returncode:
        pytest.skip(f"cannot mount a tmpfs here: {proc.stderr.decode().strip()}")
    try:
        small = mnt / "p.h5"
        write_packings(small, _packings(), {}, {})
        ckpt = mnt / "c.ckpt"
        save_checkpoint(ckpt, {"x": np.arange(4.0)}, {"cycle": 0})
        kept = small.read_bytes(), ckpt.read_bytes()
        big = {"positions": np.random.default_rng(0).random((256, 64, 2))}  # 256 KiB
        with pytest.raises(OSError) as e:
            write_h5(small, big, {}, kind="packings")
        assert e.value.errno == errno.ENOSPC and str(small) in str(e.value)
        with pytest.raises(OSError) as e:
            save_checkpoint(ckpt, big, {"cycle": 1})
        assert e.value.errno == errno.ENOSPC and str(ckpt) in str(e.value)
        assert (small.read_bytes(), ckpt.read_bytes()) == kept
        assert sorted(os.listdir(mnt)) == ["c.ckpt", "p.h5"]
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def test_large_files_are_written_directly(tmp_path, monkeypatch):
    """Above the in-memory limit the file is written straight to disk (no checksum)."""
    monkeypatch.setattr(jio, "IN_MEMORY_LIMIT", 10)
    write_packings(tmp_path / "p.h5", _packings(), {}, {})
    with h5py.File(tmp_path / "p.h5", "r") as f:
        assert not f["positions"].fletcher32
    np.testing.assert_array_equal(read_packings(tmp_path / "p.h5")[0].positions,
                                  _packings().positions)


def test_written_files_get_the_usual_permissions(tmp_path):
    """mkstemp makes 0600 temporaries; the renamed file has 0666 & ~umask."""
    mask = os.umask(0o022)
    try:
        write_packings(tmp_path / "p.h5", _packings(), {}, {})
        save_checkpoint(tmp_path / "c.ckpt", {"x": np.zeros(1)}, {})
    finally:
        os.umask(mask)
    for name in ("p.h5", "c.ckpt"):
        assert (tmp_path / name).stat().st_mode & 0o777 == 0o644, name


def test_stale_temporaries_are_found_and_the_target_never_half_written(tmp_path):
    target = tmp_path / "r.h5"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"half")
            assert stale_temporaries(target) == [tmp]  # visible while being written
            raise RuntimeError("writer died")
    assert not target.exists() and stale_temporaries(target) == []
    (tmp_path / ".r.h5.abc123.tmp").write_bytes(b"left by kill -9")
    assert [p.name for p in stale_temporaries(target)] == [".r.h5.abc123.tmp"]
