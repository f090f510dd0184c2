"""The code blocks of the documentation site (``docs/``), read as the site shows them, for the
tests to run (``tests/test_docs.py``).

A block's language says what it is: ``bash`` and ``python`` blocks are run; ``text`` (a
synopsis, an output, a diagram), ``toml`` (a spec the page shows), ``cells`` and ``json`` are
data. A block with no language is a mistake the tests name. A comment on the line before a
block may say how the tests run it:

- ``<!-- tests add to zone SUBCOMMAND: FLAGS -->`` (one or more): FLAGS are appended to every
  ``zone SUBCOMMAND`` command of the block, to make a long run tiny (the page says so);
- ``<!-- not run: REASON -->``: the block is not run, for the reason given (a GPU install, a
  copy from another machine, the suite itself).

``--8<-- "path"`` lines are included from the repository's files, as the site's snippets are.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
RUN = ("bash", "python")
DATA = ("text", "toml", "cells", "json")
ADD = re.compile(r"<!-- tests add to zone (\w+): (.*?) -->")
NOT_RUN = re.compile(r"<!-- not run: (.+?) -->")
SNIPPET = re.compile(r'^--8<-- "([^"]+?)(?::(\d+)(?::(\d+))?)?"\s*$')


@dataclass
class Block:
    page: str
    line: int
    language: str
    code: str
    additions: dict[str, str] = field(default_factory=dict)
    not_run: str | None = None

    @property
    def id(self) -> str:
        return f"{self.page}:{self.line}"


def expand_snippets(text: str) -> str:
    """Every ``--8<-- "path[:start[:end]]"`` line replaced by those lines of the file."""
    out = []
    for line in text.split("\n"):
        match = SNIPPET.match(line.strip())
        if not match:
            out.append(line)
            continue
        lines = (ROOT / match.group(1)).read_text().split("\n")
        start = int(match.group(2) or 1) - 1
        end = int(match.group(3)) if match.group(3) else len(lines)
        out.extend(lines[start:end])
    return "\n".join(out)


def blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a page, with the tests' comments before each."""
    lines = expand_snippets(page.read_text()).split("\n")
    found, i = [], 0
    name = str(page.relative_to(DOCS))
    while i < len(lines):
        line = lines[i]
        if not line.startswith("```"):
            i += 1
            continue
        language = line[3:].strip()
        end = next(j for j in range(i + 1, len(lines)) if lines[j].startswith("```"))
        block = Block(name, i + 1, language, "\n".join(lines[i + 1:end]))
        j = i - 1
        while j >= 0 and lines[j].startswith("<!--"):
            if match := ADD.match(lines[j]):
                block.additions[match.group(1)] = match.group(2)
            if match := NOT_RUN.match(lines[j]):
                block.not_run = match.group(1)
            j -= 1
        found.append(block)
        i = end + 1
    return found


def all_blocks() -> list[Block]:
    return [b for page in sorted(DOCS.rglob("*.md")) for b in blocks(page)]


def bash_script(block: Block) -> str:
    """The block as the tests run it: ``pip install`` left out (the suite's environment has
    zone and its extras), the tests' flags added to each ``zone`` command they name."""
    out = []
    for line in block.code.split("\n"):
        commands = [c.strip() for c in line.split("&&")]
        kept = []
        for command in commands:
            if command.startswith("pip install"):
                continue
            command, _, comment = command.partition(" #")
            words = command.split()
            if len(words) > 1 and words[0] == "zone" and words[1] in block.additions:
                command = f"{command.rstrip()} {block.additions[words[1]]}"
            if comment:
                command = f"{command} #{comment}"
            kept.append(command)
        if kept:
            out.append(" && ".join(kept))
    return "\n".join(out)
