"""The README and docs/*.md, run as written: every ```sh and ```python block, so the text cannot
drift from the code again.

How a block is run:
- ```sh / ```bash: each command line in turn (bash, `set -o pipefail`), in a scratch directory
  holding copies of `config/` and `calib/` and an empty `docs/` (so nothing in the checkout is
  overwritten), with the venv's `armctl` first on PATH. A command must exit 0, unless its
  comment says `(exit N` — e.g. `armctl solve p.yaml   # ... (exit 1: one is out of reach)`.
  A plain `armctl ...` line (no pipes, redirections or variables) runs in this process through
  `armctl.cli.main`, which is what the `armctl` script calls: the compiled kernels stay warm
  and the examples take seconds, not minutes; anything else runs in bash.
- ```python: the whole block as one script in the same directory; it must exit 0.
- A plain ``` block of `$ armctl ...` lines is a transcript: each command runs and every line
  shown after it must appear in its output, numbers aside (times and counts vary; words, units
  and columns must not).
- The blocks of one file share the directory, in order, so a later block may use an earlier
  one's output (`--log run.jsonl`, then `render run.jsonl`).
- An HTML comment on the line just before the fence steers it: `<!-- test: skip (why) -->`,
  `<!-- test: slow -->` (kept out of `make test`), `<!-- test: expect "text" -->` (the output
  must contain the text; repeatable), `<!-- test: needs MODULE -->` (skipped where an optional
  package the output shows, such as a benchmark's peer, is not installed).
- Lines that need hardware, root or a person are not run, and say so in the skip reason:
  serial devices (/dev/tty*, COM*), sudo, pip install, make, and the interactive commands
  (teleop, calibrate, setup, ui, sim serve).
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^```([\w-]*)\s*$")
MARKER = re.compile(r"^<!--\s*test:\s*(.*?)\s*-->\s*$")
EXIT = re.compile(r"#.*\(exit (\d+)\b")
NOT_HERE = re.compile(r"/dev/tty|/dev/pts|\bCOM\d|^\s*sudo\b|\bpip install\b|^\s*make\b|"
                      r"armctl (teleop|calibrate|setup|ui|sim serve)\b")
LANGS = {"sh": "sh", "bash": "sh", "shell": "sh", "python": "python", "py": "python",
         "": "transcript"}
TIMEOUT_S = 300
PLAIN = re.compile(r"^armctl\s[^|;&<>`$()]*$")


@dataclass(frozen=True)
class Block:
    file: Path
    line: int  # of the opening fence, 1-based
    lang: str  # "sh" or "python"
    text: str
    directives: tuple[str, ...]

    @property
    def id(self) -> str:
        return f"{self.file.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    """The runnable fenced blocks of a Markdown file, with the directives just before each."""
    out: list[Block] = []
    lines = path.read_text(encoding="utf-8").splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1).lower()
        j = i + 1
        while j < len(lines) and not lines[j].startswith("```"):
            j += 1
        directives: list[str] = []
        k = start - 1
        while k >= 0 and MARKER.match(lines[k]):
            directives.insert(0, MARKER.match(lines[k]).group(1))
            k -= 1
        body = lines[start + 1:j]
        if lang in LANGS and (lang or any(line.startswith("$ ") for line in body)):
            out.append(Block(path, start + 1, LANGS[lang], "\n".join(lines[start + 1:j]),
                             tuple(directives)))
        i = j + 1
    return out


ALL = [b for doc in DOCS for b in blocks(doc)]


def _param(block: Block):
    marks = []
    if any(d == "slow" for d in block.directives) or "armctl bench" in block.text:
        marks.append(pytest.mark.slow)
    return pytest.param(block, id=block.id, marks=marks)


@pytest.fixture(scope="module")
def workdirs(tmp_path_factory) -> dict[Path, Path]:
    return {}


def _workdir(workdirs: dict[Path, Path], tmp_path_factory, doc: Path) -> Path:
    if doc not in workdirs:
        where = tmp_path_factory.mktemp(doc.stem)
        for name in ("config", "calib"):
            shutil.copytree(ROOT / name, where / name)
        (where / "docs").mkdir()
        workdirs[doc] = where
    return workdirs[doc]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.setdefault("MPLBACKEND", "Agg")
    return env


def _in_process(argv: list[str], cwd: Path) -> tuple[int, str, str]:
    """`armctl ARGV` through `armctl.cli.main` in `cwd`: (exit code, stdout, stderr)."""
    from armctl.cli import main

    out, err = io.StringIO(), io.StringIO()
    here = Path.cwd()

    def too_long(signum, frame):
        raise TimeoutError(f"`armctl {' '.join(argv)}` ran longer than {TIMEOUT_S} s")

    previous = signal.signal(signal.SIGALRM, too_long)
    signal.alarm(TIMEOUT_S)
    try:
        os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(argv)
            except SystemExit as exc:  # --help, --version, argparse errors
                code = exc.code if isinstance(exc.code, int) else 0 if exc.code is None else 2
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
        os.chdir(here)
    return code, out.getvalue(), err.getvalue()


def commands(text: str) -> list[tuple[str, int]]:
    """(command, expected exit code) per line; comment-only and blank lines dropped."""
    out = []
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = EXIT.search(line)
        out.append((line, int(m.group(1)) if m else 0))
    return out


def expectations(block: Block) -> list[str]:
    return [m.group(1) for d in block.directives for m in re.finditer(r'expect "([^"]*)"', d)]


def test_the_docs_have_runnable_examples():
    """The harness finds the blocks (a renamed fence would otherwise test nothing)."""
    assert len(ALL) >= 10 and {b.lang for b in ALL} == {"sh", "python", "transcript"}
    assert {b.file.name for b in ALL} >= {"README.md", "hardware.md"}


@pytest.mark.parametrize("block", [_param(b) for b in ALL])
def test_example_runs_as_written(block: Block, workdirs, tmp_path_factory):
    for d in block.directives:
        if d.startswith("skip"):
            pytest.skip(d)
        if d.startswith("needs "):
            pytest.importorskip(d.removeprefix("needs ").strip())
    if block.lang == "python" and "matplotlib" in block.text:
        pytest.importorskip("matplotlib")
    cwd = _workdir(workdirs, tmp_path_factory, block.file)
    if block.lang == "transcript":
        return _transcript(block, cwd)
    if block.lang == "python":
        script = cwd / f"block_{block.line}.py"
        script.write_text(block.text + "\n", encoding="utf-8")
        runs = [([sys.executable, str(script)], 0, f"python block at line {block.line}")]
    else:
        runs = []
        skipped = []
        for line, code in commands(block.text):
            if NOT_HERE.search(line):
                skipped.append(line.split("#")[0].strip())
                continue
            runs.append((None if PLAIN.match(line.split("#")[0].strip()) else
                         ["bash", "-c", f"set -o pipefail; {line}"], code, line))
        if not runs:
            pytest.skip(f"needs hardware, root or a person: {'; '.join(skipped)}")
    output = ""
    for argv, code, shown in runs:
        if argv is None:
            got, out, err = _in_process(shlex.split(shown, comments=True)[1:], cwd)
        else:
            proc = subprocess.run(argv, cwd=cwd, env=_env(), capture_output=True, text=True,
                                  timeout=TIMEOUT_S, stdin=subprocess.DEVNULL)
            got, out, err = proc.returncode, proc.stdout, proc.stderr
        output += out + err
        assert got == code, (
            f"{block.id}: `{shown}` exited {got}, the text says {code}\n{out}{err}")
        assert "Traceback" not in err, f"{block.id}: `{shown}`\n{err}"
    for text in expectations(block):
        assert text in output, f"{block.id}: the text claims {text!r}; the output was\n{output}"


def _tracked_text_files() -> list[Path]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip("not a git checkout")
    return [ROOT / name for name in out.stdout.split()
            if Path(name).suffix in {".py", ".md", ".yaml", ".json", ".toml", ".txt", ""}
            and (ROOT / name).is_file()]


def test_every_pointer_to_a_document_names_a_file_that_exists():
    """Code, configs, messages and docs point at docs/*.md (and README.md, CHANGELOG.md), never
    at a design note the repo does not carry."""
    design = "DESIGN" + ".md"  # spelled apart so this file does not point at it either
    pointer = re.compile(r"(?<![/\w.-])((?:docs/)?[\w-]+\.md)\b")  # not the end of a URL
    missing = []
    for path in _tracked_text_files():
        text = path.read_text(encoding="utf-8", errors="replace")
        assert design not in text, f"{path.relative_to(ROOT)} points at {design}"
        for name in set(pointer.findall(text)):
            here = (path.parent / name) if not name.startswith("docs/") else ROOT / name
            if not (here.is_file() or (ROOT / name).is_file() or (ROOT / "docs" / name).is_file()):
                missing.append(f"{path.relative_to(ROOT)}: {name}")
    assert not missing, missing


def _masked(line: str) -> str:
    return " ".join(re.sub(r"[-+]?\d+(?:[.,]\d+)*", "#", line).split())


def _transcript(block: Block, cwd: Path) -> None:
    """Each `$ armctl ...` of a plain block runs; the lines shown after it must be in its output
    with numbers masked."""
    steps: list[tuple[str, list[str]]] = []
    for line in block.text.splitlines():
        if line.startswith("$ "):
            steps.append((line[2:], []))
        elif steps and line.strip():
            steps[-1][1].append(line)
    ran = 0
    for command, shown in steps:
        plain = command.split("#")[0].strip()
        if NOT_HERE.search(command) or not PLAIN.match(plain):
            continue
        code, out, err = _in_process(shlex.split(plain)[1:], cwd)
        assert code == 0 and "Traceback" not in err, f"{block.id}: `{plain}` exited {code}\n{err}"
        got = {_masked(x) for x in (out + err).splitlines()}
        for line in shown:
            assert _masked(line) in got, (
                f"{block.id}: `{plain}` no longer prints a line like\n  {line}\nit printed\n"
                f"{out}{err}")
        ran += 1
    if not ran:
        pytest.skip("a transcript of commands that need hardware or never end")
