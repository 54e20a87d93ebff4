"""Living docs: every ```python block of docs/*.md runs (README.md's: tests/test_api.py).

The blocks of one file run in order in one namespace (a later block may use what an
earlier one made), in a temporary directory; a block that needs a packing or a run file
makes it itself, with tiny sizes. Shell blocks (``` without ``python``) are not run.
"""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# README.md's blocks run in tests/test_api.py (its `readme` fixture), which also checks
# what they return; running them a second time here would only cost a minute.
FILES = sorted((ROOT / "docs").glob("*.md"))
BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.M | re.S)

# (file, block index) -> why the block is expected to fail for now. The block and the
# ones after it in that file are not run: remove the entry as soon as the block is fixed.
XFAIL: dict[tuple[str, int], str] = {}


def blocks(path: Path) -> list[str]:
    return BLOCK.findall(path.read_text())


def test_block_pattern():
    text = "a\n```python\nx = 1\n```\n```\nshell\n```\n```python\ny = x\n```\n"
    assert re.compile(BLOCK.pattern, BLOCK.flags).findall(text) == ["x = 1\n", "y = x\n"]


@pytest.mark.parametrize("path", [p for p in FILES if blocks(p)],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_python_blocks_run(path, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MPLBACKEND", "Agg")
    name = str(path.relative_to(ROOT))
    namespace = {"__name__": "__docs__"}
    for k, code in enumerate(blocks(path)):
        where = f"{name}, python block {k}"
        if (name, k) in XFAIL:
            # not executed (the block may be slow), and neither are the ones after it
            pytest.xfail(f"{where}: {XFAIL[(name, k)]}")
        try:
            exec(compile(code, where, "exec"), namespace)
        except Exception as e:  # noqa: BLE001 - reported with the block's location
            raise AssertionError(f"{where} failed: {type(e).__name__}: {e}") from e
