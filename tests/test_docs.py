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


# -- shell transcripts ----------------------------------------------------------
#
# A fenced block (``text`` or ``console``) with lines that start with ``$ ``
# is a transcript: each command (continued by a trailing backslash) is
# followed by what it prints, stdout and stderr together, up to the next
# command (a quoted string may span lines too).  Lines starting with ``#``
# are comments.  The test runs every
# transcript of the README and docs/ in a scratch directory (``specs/``
# beside it, ``artifacts/`` with fresh controllers of the specs the docs
# use) and compares what each command prints with the text, times (``12.3
# ms``, ``0.4 s``) aside; a command exits 0, or 2 where its text ends with
# ``symctl: error: ...``.  ``/tmp/`` in a command is the test's own
# directory.  ``make`` commands are the reader's set-up and are not run (a
# block that shows a make target's output is marked as not run).  A block
# preceded by ``<!-- transcript: not run (WHY) -->`` is skipped, with its
# reason.

DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]

#: the controllers the transcripts read: file in artifacts/ -> spec
TRANSCRIPT_ARTIFACTS = {
    "demo.h5": "specs/tiny/demo.yaml",
    "dcdc.h5": "specs/scots/dcdc.yaml",
    "scots-vehicle.h5": "specs/scots/vehicle.yaml",
    **{f"uav-{t}.h5": f"specs/uav/{t}.yaml" for t in ("a1", "a2", "a3", "a4", "base")},
}

NOT_RUN = re.compile(r"<!--\s*transcript:\s*not run\s*\(([^)]*)\)\s*-->\s*$")
BAR = re.compile(r"^\s*\w[\w ]*:\s+\d+%\|")
TIME = re.compile(r"\b\d+(?:\.\d+)?(?:e-?\d+)? ?(?:ms|s)\b")


def transcripts(text):
    """The transcripts of a markdown text: [(line, skip reason or None,
    [(command, expected lines)])]."""
    out = []
    for m in FENCE.finditer(text):
        if m.group(1) not in ("text", "console") or not re.search(r"^\$ ", m.group(2), re.M):
            continue
        line = text.count("\n", 0, m.start()) + 1
        before = text[:m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        skip = NOT_RUN.search(before)
        steps = []
        lines = m.group(2).splitlines()
        k = 0
        while k < len(lines):
            ln = lines[k]
            k += 1
            if not ln.startswith("$ "):
                if ln.startswith("#") or not ln.strip():
                    continue
                raise AssertionError(f"line {line + k}: output before the first command")
            cmd = ln[2:]
            while (cmd.endswith("\\") or _open_quote(cmd)) and k < len(lines):
                cmd = cmd + "\n" + lines[k]
                k += 1
            want = []
            while k < len(lines) and not lines[k].startswith("$ "):
                if not lines[k].startswith("#"):
                    want.append(lines[k].rstrip())
                k += 1
            while want and not want[-1]:
                want.pop()
            steps.append((cmd, want))
        out.append((line, skip.group(1) if skip else None, steps))
    return out


def expected_exit(want):
    """The exit status a transcript's command must have: 2 when what it
    shows ends with symctl's one-line error, else 0."""
    return 2 if want and want[-1].startswith("symctl: error: ") else 0


def _open_quote(cmd):
    """Whether a quoted string of ``cmd`` runs on to the next line."""
    import shlex

    try:
        shlex.split(cmd)
    except ValueError:
        return True
    return False


def _norm(lines):
    """Times replaced, progress bars (tqdm's, on stderr) and blank lines dropped."""
    return [TIME.sub("<time>", ln.rstrip()) for ln in lines
            if ln.strip() and not BAR.match(ln)]


def run_transcripts(steps, cwd, tmp, env):
    """Run the commands ``[(line, command, expected)]`` of one file's
    transcripts in one shell (variables carry over from block to block);
    yields (line, command, expected, printed lines, exit status)."""
    import subprocess
    import uuid

    mark = f"@@{uuid.uuid4().hex}@@"
    script = []
    for line, cmd, want in steps:
        if cmd.lstrip().startswith("make ") and want:
            raise AssertionError(f"line {line}: `{cmd}` shows output but make is not run: "
                                 "mark the block `<!-- transcript: not run (...) -->`")
    todo = [s for s in steps if not s[1].lstrip().startswith("make ")]
    for _, cmd, _ in todo:
        script.append(f"{{ {cmd.replace('/tmp/', str(tmp) + '/')}\n}} 2>&1\necho \"{mark}$?\"")
    r = subprocess.run(["bash", "-c", "\n".join(script)], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=900)
    parts = r.stdout.split(mark)
    assert len(parts) == len(todo) + 1, (r.stdout, r.stderr)
    for i, (line, cmd, want) in enumerate(todo):
        # parts[i]: the exit status of command i - 1 (a line), then what i printed
        text = parts[i].split("\n", 1)[1] if i else parts[i]
        rc = int(parts[i + 1].split("\n", 1)[0])
        yield line, cmd, want, text.splitlines(), rc


def test_the_transcript_parser():
    text = ("x\n```text\n$ a \\\n    b\none\n\n# note\n$ c\n```\n"
            "<!-- transcript: not run (needs X) -->\n```console\n$ d\n```\n```text\nno\n```\n")
    got = transcripts(text)
    assert got == [(2, None, [("a \\\n    b", ["one"]), ("c", [])]),
                   (11, "needs X", [("d", [])])]
    assert _norm(["took 11.6 ms; 0.4 s, 3 cells", "", "verify:   0%|    | 0.00/1.24M"]) == \
        ["took <time>; <time>, 3 cells"]
    assert expected_exit(["symctl: error: no such file"]) == 2
    assert expected_exit(["{}", "symctl: stopgap: 3 cells"]) == expected_exit([]) == 0


@pytest.fixture(scope="module")
def doc_artifacts(tmp_path_factory):
    import subprocess

    d = tmp_path_factory.mktemp("doc-artifacts")
    symctl = str(Path(os.sys.executable).with_name("symctl"))
    for name, spec in TRANSCRIPT_ARTIFACTS.items():
        r = subprocess.run([symctl, "synthesize", str(ROOT / spec), "-o", str(d / name), "-q"],
                           capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
    return d


@pytest.mark.slow
@pytest.mark.cli
def test_every_transcript_prints_what_it_shows(doc_artifacts, tmp_path):
    """Every shell transcript of the README and docs/ prints what it shows,
    and every command exits 0, or 2 where what it shows ends with symctl's
    error line.  A file's transcripts run in one shell, in
    order, on one copy of the controllers; the files run in order, and a
    later one may read what an earlier one wrote under /tmp/."""
    import shutil

    env = dict(os.environ)
    env["PATH"] = os.path.dirname(os.sys.executable) + os.pathsep + env.get("PATH", "")
    env.pop("SYMCTL_PROGRESS", None)
    shared = tmp_path / "tmp"
    shared.mkdir()
    problems, ran, skipped = [], 0, []
    for doc in DOCS:
        rel = doc.relative_to(ROOT)
        steps = []
        for line, skip, block in transcripts(doc.read_text()):
            if skip:
                skipped.append(f"{rel}:{line} ({skip})")
            else:
                steps += [(line, cmd, want) for cmd, want in block]
        if not steps:
            continue
        cwd = tmp_path / doc.stem
        (cwd / "artifacts").mkdir(parents=True)
        (cwd / "specs").symlink_to(ROOT / "specs")
        for f in doc_artifacts.iterdir():
            shutil.copy(f, cwd / "artifacts" / f.name)
        for line, cmd, want, printed, rc in run_transcripts(steps, cwd, shared, env):
            ran += 1
            if rc != expected_exit(want) or _norm(printed) != _norm(want):
                problems.append(f"{rel}:{line}: $ {cmd}\n  exit {rc}; shows:\n    "
                                + "\n    ".join(want) + "\n  prints:\n    "
                                + "\n    ".join(_norm(printed)))
    assert not problems, f"{len(problems)} of {ran} commands differ:\n" + "\n".join(problems)
    assert ran >= 60, ran
    print(f"{ran} commands; not run: {skipped}")
