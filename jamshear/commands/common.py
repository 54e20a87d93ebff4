"""Helpers shared by subcommands (argument parsing of sample selections, files)."""

from __future__ import annotations

from jamshear.checks import ParameterError


def parse_samples(text: str | None, n_available: int):
    """``"0,2,5-7"`` → sorted unique indices; None → all. Checked against the file."""
    if text is None:
        return list(range(n_available))
    out = set()
    try:
        for part in text.split(","):
            part = part.strip()
            if "-" in part:
                a, b = part.split("-", 1)
                out.update(range(int(a), int(b) + 1))
            elif part:
                out.add(int(part))
    except ValueError:
        raise ParameterError(f"samples={text!r} is not a list like '0,2,5-7' of indices "
                             f"in 0..{n_available - 1}") from None
    bad = [i for i in sorted(out) if not 0 <= i < n_available]
    if bad or not out:
        raise ParameterError(
            f"samples={text!r} selects {bad or 'nothing'}: allowed indices are "
            f"0..{n_available - 1}")
    return sorted(out)


def check_output_path(path, option: str = "--out"):
    """Refuse, before any work, an output path that cannot be written: an existing
    directory, or a parent that is not a writable directory. Returns a ``Path``."""
    import os
    from pathlib import Path

    p = Path(path)
    if str(path) == "" or p.is_dir():
        raise ParameterError(f"{option}={str(path)!r} is a directory, expected a file path")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:  # created on writing
        parent = parent.parent
    if not parent.is_dir():
        raise ParameterError(f"{option}={str(path)!r}: {str(parent)!r} is not a directory")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ParameterError(f"{option}={str(path)!r}: directory {str(parent)!r} is not "
                             "writable")
    return p


def remove_stale_temporaries(path) -> None:
    """Delete temporary files that a killed writer left next to ``path``."""
    import contextlib

    from jamshear.io import stale_temporaries

    for tmp in stale_temporaries(path):
        with contextlib.suppress(OSError):
            tmp.unlink()
