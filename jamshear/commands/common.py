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
        raise ParameterError(f"samples={text!r} is not a list like '0,2,5-7'") from None
    bad = [i for i in sorted(out) if not 0 <= i < n_available]
    if bad or not out:
        raise ParameterError(
            f"samples={text!r} selects {bad or 'nothing'}: allowed indices are "
            f"0..{n_available - 1}")
    return sorted(out)
