"""docs/api.md cannot rot: its ``python`` blocks run in order, in one
namespace, in a temporary directory with ``specs/`` beside it and
matplotlib's Agg backend, and what each block prints must equal the
``text`` block that follows it (when one does)."""

from __future__ import annotations

import contextlib
import io
import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
API_MD = ROOT / "docs" / "api.md"

FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)


def blocks(text):
    """The fenced blocks of a markdown text: [(language, code, line)]."""
    return [(m.group(1), m.group(2), text.count("\n", 0, m.start()) + 1)
            for m in FENCE.finditer(text)]


def cells(text):
    """The python blocks, each with the output that follows it: [(code,
    line, expected output or None)].  An output block is a ``text`` block
    with nothing but blank lines between it and the python block."""
    out = []
    found = list(FENCE.finditer(text))
    for i, m in enumerate(found):
        if m.group(1) != "python":
            continue
        expected = None
        if i + 1 < len(found) and found[i + 1].group(1) == "text" and \
                not text[m.end():found[i + 1].start()].strip():
            expected = found[i + 1].group(2)
        out.append((m.group(2), text.count("\n", 0, m.start()) + 1, expected))
    return out


def run_cells(text, directory, source=API_MD, ns=None):
    """Run the python blocks in ``directory`` (in the namespace ``ns``);
    yields (line, expected, printed)."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    ns = {"__name__": "__api_tour__"} if ns is None else ns
    old = os.getcwd()
    os.chdir(directory)
    try:
        for code, line, expected in cells(text):
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf):
                exec(compile(code, f"{source}:{line}", "exec"), ns)
            yield line, expected, buf.getvalue()
    finally:
        os.chdir(old)
        import matplotlib.pyplot as plt

        plt.close("all")


def test_the_fence_parser_finds_every_block():
    text = "a\n```python\nx = 1\n```\n\n```text\n1\n```\n```sh\nls\n```\n```python\ny\n```\n"
    assert [b[0] for b in blocks(text)] == ["python", "text", "sh", "python"]
    assert cells(text) == [("x = 1\n", 2, "1\n"), ("y\n", 12, None)]


def test_api_tour_runs_and_prints_what_it_shows(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    (tmp_path / "specs").symlink_to(ROOT / "specs")
    text = API_MD.read_text()
    ran = 0
    for line, expected, printed in run_cells(text, tmp_path):
        ran += 1
        if expected is not None:
            want = [ln.rstrip() for ln in expected.strip("\n").splitlines()]
            got = [ln.rstrip() for ln in printed.strip("\n").splitlines()]
            assert got == want, f"docs/api.md:{line}: the block prints\n{printed}"
    assert ran == len(cells(text)) >= 10
    # the figure the tour draws (and shows as docs/api-winning-slice.png)
    assert (tmp_path / "winning-slice.png").stat().st_size > 10_000
    assert (ROOT / "docs" / "api-winning-slice.png").exists()


def test_readme_python_example_runs(tmp_path, monkeypatch):
    """The README's Python API example (its comments show what it gives)."""
    pytest.importorskip("matplotlib")
    (tmp_path / "specs").symlink_to(ROOT / "specs")
    (tmp_path / "artifacts").mkdir()
    text = (ROOT / "README.md").read_text()
    assert len(cells(text)) == 1
    ns = {}
    for _ in run_cells(text, tmp_path, ROOT / "README.md", ns):
        pass
    assert (tmp_path / "artifacts" / "demo.h5").exists()
    # what its comments say
    code = cells(text)[0][0]
    assert "# 65.0, array([1., 0.333])" in code and "# 187, (T + 1, 200, 3)" in code
    ctrl, mc = ns["ctrl"], ns["mc"]
    assert mc.report.reached == 187 and mc.states.shape[1:] == (200, 3)
    assert len(ctrl.history) == 1 and ctrl.path == "artifacts/demo.h5"
