"""Every code block of README.md and docs/ runs as written.

Shell blocks (```bash) run in order, page by page, with ``bash -euo pipefail`` in a fresh copy of
the demo's folder (``usdbrdf demo demo``, built once), the way a user who ran the set-up has it:
``.venv`` there is this interpreter's environment, ``../shared`` the real data (blocks naming it
skip when it is absent). A ``"quoted"`` fragment in a comment of a block is what that block must
print (``...`` between fragments). Python blocks (```pycon) run as doctests in the same folder.
A block that cannot run here is marked on the line before it with
``<!-- docs-test: skip (why) -->``; each such block is a test of its own that skips, saying why.
A block whose text is the same as one run before (docs/quickstart.md repeats the README's) runs
once: a later page's copy is said to have run there; nothing after it in the page depends on
it (each page's blocks build on the demo's files only).
"""

from __future__ import annotations

import doctest
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from .conftest import DATA, ROOT, SHARED

PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELL = {"bash", "sh", "shell"}
PYTHON = {"pycon", "python"}
SKIP = re.compile(r"<!--\s*docs-test:\s*skip\s*\((.+)\)\s*-->")
FENCE = re.compile(r"^```(\S*)\s*$")


@dataclass
class Block:
    page: Path
    line: int
    lang: str
    text: str
    skip: str | None

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a Markdown page, with the skip mark on the line before."""
    out, lines, i = [], page.read_text().splitlines(), 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        start, lang = i, m.group(1)
        i += 1
        while i < len(lines) and not FENCE.match(lines[i]):
            i += 1
        before = next((s for s in reversed(lines[:start]) if s.strip()), "")
        mark = SKIP.search(before)
        out.append(Block(page, start + 1, lang, "\n".join(lines[start + 1:i]) + "\n",
                         mark.group(1) if mark else None))
        i += 1
    return out


ALL = [b for p in PAGES for b in blocks(p)]
RUN_PAGES = [p for p in PAGES if any(b.skip is None for b in blocks(p))]


def test_every_block_has_a_known_language():
    unknown = [b.id for b in ALL if b.lang not in SHELL | PYTHON | {"text"}]
    assert not unknown, f"code blocks without a runnable language (bash, pycon, text): {unknown}"


@pytest.mark.parametrize("block", [b for b in ALL if b.skip], ids=lambda b: b.id)
def test_marked_block_skips(block):
    pytest.skip(f"{block.id} is not run here: {block.skip}")


@pytest.fixture(scope="session")
def demo_folder(tmp_path_factory) -> Path:
    """What the set-up's first command leaves: the demo in ``demo/`` (built once)."""
    home = tmp_path_factory.mktemp("docs-demo")
    subprocess.run([sys.executable, "-m", "brdf_usd.cli", "-q", "demo", "demo"], cwd=home,
                   env=_env(), check=True, capture_output=True, timeout=900)
    return home


def _env() -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONDONTWRITEBYTECODE="1")
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.pop("BRDF_USD_SHARED", None)  # ../shared, as the pages say
    return env


def _workdir(tmp_path: Path, demo: Path) -> Path:
    """A copy of the demo's folder as the repository root, with .venv and ../shared."""
    work = tmp_path / "repo"
    shutil.copytree(demo, work, symlinks=True)
    (work / ".venv").symlink_to(Path(sys.prefix))
    if SHARED.is_dir():
        (tmp_path / "shared").symlink_to(SHARED.resolve())
    return work


def _expected(block: Block) -> list[list[str]]:
    """The quoted fragments in the block's comments: what it must print."""
    out = []
    for line in block.text.splitlines():
        _, hash_, comment = line.partition("#")
        if hash_:
            out += [q.split("...") for q in re.findall(r'"([^"]+)"', comment)]
    return out


#: Text of each block run so far (this session) -> where it ran.
_RAN: dict[str, str] = {}


@pytest.mark.slow
@pytest.mark.parametrize("page", RUN_PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_page_blocks_run(page, demo_folder, tmp_path, monkeypatch):
    work = _workdir(tmp_path, demo_folder)
    for block in blocks(page):
        if block.skip:
            continue
        if block.text in _RAN:
            print(f"{block.id}: the same block as {_RAN[block.text]}, run there")
            continue
        if "../shared" in block.text and not DATA.is_dir():
            pytest.skip(f"{block.id} reads ../shared/data: real data not available at {DATA}")
        if block.lang in SHELL:
            r = subprocess.run(["bash", "-euo", "pipefail", "-c", block.text], cwd=work,
                               env=_env(), capture_output=True, text=True, timeout=900)
            said = r.stdout + r.stderr
            assert r.returncode == 0, f"{block.id} exited {r.returncode}:\n{said[-3000:]}"
            assert "Traceback" not in said, f"{block.id} printed a traceback:\n{said[-3000:]}"
            for parts in _expected(block):
                pos = 0
                for part in (p.strip() for p in parts):
                    found = said.find(part, pos)
                    assert found >= 0, f"{block.id}: {part!r} not in its output:\n{said[-3000:]}"
                    pos = found + len(part)
        elif block.lang in PYTHON:
            monkeypatch.chdir(work)
            test = doctest.DocTestParser().get_doctest(block.text, {}, block.id, str(page),
                                                       block.line)
            runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS
                                           | doctest.NORMALIZE_WHITESPACE)
            runner.run(test)
            result = runner.summarize(verbose=False)
            assert test.examples, f"{block.id}: a Python block without >>> examples"
            assert result.failed == 0, f"{block.id}: {result.failed} example(s) failed"
        _RAN[block.text] = block.id
