"""Every shell and Python block of README.md and docs/*.md runs here, so a recipe cannot rot.

A fenced block's language says what it is: ``sh``/``bash`` (run by bash, ``set -euo
pipefail``), ``python`` (run by this interpreter), ``text`` (a diagram, a listing, a usage
synopsis: never run). A block with no language fails this test. HTML comments on the lines
right above a block's fence steer it, and say so in the document itself:

``<!-- doc-test: not run: REASON -->``
    the block is not run here, for REASON (the paths it names must still exist);
``<!-- doc-test: parse only: REASON -->``
    every ``python -m cosim ...`` line of the block is parsed by the command's own argument
    parser (an option renamed or removed fails) but not run, for REASON;
``<!-- doc-test: replace "OLD" "NEW" -->``
    run the block with every OLD replaced by NEW (shorter stop times, a scratch directory);
    OLD must occur in the block, so a stale substitution fails;
``<!-- doc-test: needs ecos -->``
    the block runs the Ecos engine: it fails naming Debian's libtbb12 where that is missing,
    like the other Ecos tests.

Each block runs in a fresh scratch directory that holds links to the repository's ``build``
(the session's built FMUs), ``cosim``, ``tests``, ``bench``, ``src``, ``fmus``, ``scripts``
and ``.venv`` (this interpreter's environment), with this interpreter's ``bin`` first on
``PATH`` (``python`` is this interpreter), so ``--out results/...`` never writes into the
repository. Cost: about 1-3 s of start-up per block plus its runs, ~1-2 min in all.
"""

from __future__ import annotations

import os
import pathlib
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass, field

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RUNNABLE = {"sh": "bash", "bash": "bash", "shell": "bash", "python": "python"}
NOT_RUN = {"text"}
#: Top-level names a block may use from the repository (linked into its scratch directory).
LINKED = ("cosim", "tests", "bench", "src", "fmus", "scripts", "build_fmus.py", "pyproject.toml")
#: A block's slowest honest run on the 2-core CI machine (a 1 s co-simulation, a tune of
#: one generation) stays far below this [s].
BLOCK_TIMEOUT = 600
_DIRECTIVE = re.compile(r"^<!--\s*doc-test:\s*(.*?)\s*-->\s*$")
_FENCE = re.compile(r"^```\s*([\w+-]*)\s*$")
_PATH = re.compile(r"(?<![\w./-])((?:bench|tests|scripts|cosim|src|fmus|docs)/[\w./-]+"
                   r"\.(?:py|toml|sh|md|c)|build_fmus\.py)\b")


@dataclass
class Block:
    """One fenced block of a document."""

    document: pathlib.Path
    line: int  # 1-based line of the opening fence
    language: str
    text: str
    directives: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"{self.document.relative_to(ROOT)}:{self.line}"


def blocks(path: pathlib.Path) -> list[Block]:
    """The fenced blocks of a markdown file with the doc-test directives above each."""
    lines = path.read_text(encoding="utf-8").splitlines()
    found, i = [], 0
    while i < len(lines):
        opening = _FENCE.match(lines[i])
        if not opening:
            i += 1
            continue
        directives, j = [], i - 1
        while j >= 0 and _DIRECTIVE.match(lines[j]):
            directives.insert(0, _DIRECTIVE.match(lines[j]).group(1))
            j -= 1
        end = next(k for k in range(i + 1, len(lines)) if lines[k].strip() == "```")
        found.append(Block(path, i + 1, opening.group(1).lower(), "\n".join(lines[i + 1:end]),
                           directives))
        i = end + 1
    return found


ALL_BLOCKS = [b for doc in DOCUMENTS for b in blocks(doc)]


def _prepared(block: Block) -> tuple[str, str | None, bool]:
    """(the text to run, the reason it is not run or None, whether it needs Ecos)."""
    text, reason, ecos = block.text, None, False
    for directive in block.directives:
        verb, _, rest = directive.partition(" ")
        if directive.startswith(("not run:", "parse only:")):
            reason = directive.partition(":")[2].strip()
            assert reason, f"{block.name}: {directive!r} needs a reason"
        elif verb == "replace":
            old, new = shlex.split(rest)
            assert old in text, f"{block.name}: replace {old!r}: not in the block (stale?)"
            text = text.replace(old, new)
        elif directive == "needs ecos":
            ecos = True
        else:
            pytest.fail(f"{block.name}: unknown doc-test directive {directive!r}")
    return text, reason, ecos


def test_every_block_says_what_it_is():
    unnamed = [b.name for b in ALL_BLOCKS if b.language not in (*RUNNABLE, *NOT_RUN)]
    assert not unnamed, ("blocks without a language (sh, bash, python or text): "
                         + ", ".join(unnamed))
    assert len([b for b in ALL_BLOCKS if b.language in RUNNABLE]) >= 15  # the docs' recipes


def test_paths_named_by_the_blocks_exist():
    missing = [f"{b.name}: {p}" for b in ALL_BLOCKS for p in _PATH.findall(b.text)
               if not (ROOT / p).exists()]
    assert not missing, "blocks name files that do not exist: " + "; ".join(missing)


def _parse_cosim_lines(block: Block) -> int:
    """Parse each ``python -m cosim ARGS`` line with the command's own parser; the count."""
    import importlib

    from cosim import cli
    from cosim.cli.args import DELEGATED_MODULES

    parsed = 0
    for line in block.text.replace("\\\n", " ").splitlines():
        words = shlex.split(line, comments=True)
        if "-m" not in words or words[words.index("-m") + 1:words.index("-m") + 2] != ["cosim"]:
            continue
        args = words[words.index("-m") + 2:]
        try:
            if args and args[0] in DELEGATED_MODULES:
                module = importlib.import_module(DELEGATED_MODULES[args[0]])
                module.build_parser().parse_args(args[1:])
            else:
                cli.build_parser().parse_args(args)
        except SystemExit as exc:
            pytest.fail(f"{block.name}: {line.strip()!r} does not parse (exit {exc.code})")
        parsed += 1
    return parsed


@pytest.mark.parametrize("block", [b for b in ALL_BLOCKS
                                   if any(d.startswith("parse only:") for d in b.directives)],
                         ids=lambda b: b.name)
def test_parse_only_blocks_parse(block):
    assert _parse_cosim_lines(block) >= 1, f"{block.name}: no 'python -m cosim' line to parse"


def _scratch(tmp_path: pathlib.Path, built_dir: pathlib.Path) -> dict[str, str]:
    for name in LINKED:
        (tmp_path / name).symlink_to(ROOT / name)
    (tmp_path / "build").symlink_to(built_dir)
    (tmp_path / ".venv").symlink_to(pathlib.Path(sys.prefix))
    env = dict(os.environ)
    env["PATH"] = f"{pathlib.Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.mark.slow  # ~20 blocks, each a fresh interpreter and a short run: ~1-2 min in all
@pytest.mark.fmu
@pytest.mark.parametrize("block", [b for b in ALL_BLOCKS if b.language in RUNNABLE],
                         ids=lambda b: b.name)
def test_block_runs(block, tmp_path, built_dir, request):
    text, reason, ecos = _prepared(block)
    if reason is not None:
        pytest.skip(f"not run here: {reason}")
    if ecos:
        request.getfixturevalue("ecos_engine")
    env = _scratch(tmp_path, built_dir)
    if RUNNABLE[block.language] == "bash":
        command = ["bash", "-c", "set -euo pipefail\n" + text]
    else:
        script = tmp_path / "block.py"
        script.write_text(text + "\n")
        command = [sys.executable, str(script)]
    proc = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=BLOCK_TIMEOUT)
    assert proc.returncode == 0, (f"{block.name} failed (rc {proc.returncode}):\n{text}\n"
                                  f"--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n"
                                  f"{proc.stderr[-3000:]}")
