"""The documentation holds together: links resolve, the README stays a short guide, its
command table is the command line's, and the commands the docs show parse.

No subprocesses: the command line is read from ``dogzilla_gait.cli`` itself.
"""

from __future__ import annotations

import re
import shlex
from collections import Counter
from pathlib import Path
from typing import Dict, Iterator, List, Set, Tuple
from urllib.parse import unquote

import pytest

from dogzilla_gait import cli

REPO = Path(__file__).resolve().parents[1]
README = REPO / "README.md"
README_MAX_LINES = 250

# The pages whose links must resolve: the README, the changelog, everything under docs/,
# and the two package READMEs the docs link to.
DOC_FILES = sorted(
    [
        README,
        REPO / "CHANGELOG.md",
        *(REPO / "docs").rglob("*.md"),
        REPO / "dogzilla_gait" / "deploy" / "README.md",
        REPO / "dogzilla_gait" / "envs" / "assets" / "dogzilla" / "README.md",
    ]
)

FENCE = re.compile(r"^(```|~~~)")
LINK = re.compile(r"\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^()\s<>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
INLINE_CODE = re.compile(r"(`+)(.+?)\1")
SCHEME = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*:")
HEADING = re.compile(r"^(#{1,6})\s+(.*?)\s*#*\s*$")


def rel(path: Path) -> str:
    return str(path.relative_to(REPO))


def prose_lines(text: str) -> Iterator[Tuple[int, str]]:
    """(line number, line) outside fenced code blocks."""
    in_fence = False
    for number, line in enumerate(text.splitlines(), 1):
        if FENCE.match(line.lstrip()):
            in_fence = not in_fence
            continue
        if not in_fence:
            yield number, line


def fenced_blocks(text: str) -> List[Tuple[str, List[str]]]:
    """Every fenced code block: (its info string, its lines)."""
    blocks: List[Tuple[str, List[str]]] = []
    current = None
    for line in text.splitlines():
        stripped = line.lstrip()
        if FENCE.match(stripped):
            if current is None:
                current = (stripped[3:].strip(), [])
            else:
                blocks.append(current)
                current = None
        elif current is not None:
            current[1].append(line)
    return blocks


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: its text lowercased, punctuation dropped, spaces to
    hyphens (links and inline code count by their text)."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = text.replace("`", "").strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(path: Path) -> Set[str]:
    """Every heading anchor of a markdown file; a repeated one gets -1, -2, ... as on GitHub."""
    seen: Counter = Counter()
    found = set()
    for _, line in prose_lines(path.read_text(encoding="utf-8")):
        match = HEADING.match(line)
        if not match:
            continue
        base = slug(match.group(2))
        found.add(base if seen[base] == 0 else f"{base}-{seen[base]}")
        seen[base] += 1
    return found


def links(path: Path) -> Iterator[Tuple[int, str]]:
    """(line number, target) of every markdown link and image outside code."""
    for number, line in prose_lines(path.read_text(encoding="utf-8")):
        for target in LINK.findall(INLINE_CODE.sub("", line)):
            yield number, target


def test_the_documentation_pages_exist():
    names = {rel(p) for p in DOC_FILES}
    for page in ("docs/robot.md", "docs/architecture.md", "docs/results/README.md"):
        assert page in names, page
    assert all(p.is_file() for p in DOC_FILES), [rel(p) for p in DOC_FILES if not p.is_file()]


@pytest.mark.parametrize("page", DOC_FILES, ids=rel)
def test_every_relative_link_resolves(page):
    """A link's file exists, and its #anchor is a heading of that file."""
    anchor_cache: Dict[Path, Set[str]] = {}
    broken = []
    for number, target in links(page):
        if SCHEME.match(target):
            continue  # a web address: not checked offline
        path_part, _, anchor = target.partition("#")
        linked = (page.parent / unquote(path_part)).resolve() if path_part else page
        where = f"{rel(page)}:{number}: {target}"
        if not linked.exists():
            broken.append(f"{where}: no such file")
            continue
        if anchor and linked.suffix == ".md":
            if linked not in anchor_cache:
                anchor_cache[linked] = anchors(linked)
            if anchor not in anchor_cache[linked]:
                broken.append(f"{where}: no heading with the anchor #{anchor}")
    assert not broken, "\n".join(broken)


def test_slugs_follow_github():
    assert slug("Closed loop on the robot's senses (`DogzillaResidual-v0`)") == (
        "closed-loop-on-the-robots-senses-dogzillaresidual-v0"
    )
    assert slug("2. Servo calibration") == "2-servo-calibration"
    assert slug("The closed loop (`deploy --policy`)") == "the-closed-loop-deploy---policy"


def test_the_readme_starts_with_the_two_set_up_and_run_commands():
    blocks = fenced_blocks(README.read_text(encoding="utf-8"))
    assert blocks, "README.md has no code block"
    commands = [line.split("#")[0].strip() for line in blocks[0][1]]
    commands = [c for c in commands if c]
    assert commands[:2] == ["make demo", "make test"], commands


def test_the_readme_is_a_short_guide():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, (
        f"README.md has {len(lines)} lines (at most {README_MAX_LINES}): move measured "
        "numbers to docs/results/ and history to docs/notes/"
    )


def command_table() -> List[Tuple[str, ...]]:
    """The commands the README's "Commands" table names: ("train",) or ("bench", "env")."""
    text = README.read_text(encoding="utf-8")
    section = re.search(r"^## Commands\n(.*?)(?=^## )", text, re.S | re.M)
    assert section, 'README.md has no "## Commands" section'
    named = []
    for line in section.group(1).splitlines():
        if not line.startswith("|"):
            continue
        first_cell = line.strip("|").split("|")[0]
        match = re.search(r"`dogzilla-gait ([a-z][\w-]*)(?: ([a-z][\w-]*))?", first_cell)
        if match:
            name, target = match.groups()
            named.append((name, target) if name == "bench" else (name,))
    return named


def test_the_command_table_has_one_row_per_command():
    named = command_table()
    declared = {(name,) for name in cli.COMMANDS} | {("bench", t) for t in cli.BENCHES}
    unknown = [" ".join(c) for c in named if c not in declared]
    assert not unknown, f"not commands of dogzilla_gait.cli: {unknown}"
    missing = sorted(" ".join(c) for c in declared - set(named))
    assert not missing, f"commands without a row in README.md's table: {missing}"
    repeated = [" ".join(c) for c, n in Counter(named).items() if n > 1]
    assert not repeated, f"commands with more than one row: {repeated}"


def shown_commands(path: Path) -> Iterator[str]:
    """Every ``dogzilla-gait ...`` command a page shows, in shell blocks or inline."""
    text = path.read_text(encoding="utf-8")
    for info, block in fenced_blocks(text):
        if info not in ("bash", "sh", "shell", "console"):
            continue
        for line in block:
            line = line.split("  #")[0].strip().rstrip("&").strip()
            if re.match(r"(nice )?dogzilla-gait \w", line):
                yield line
    yield from re.findall(r"`((?:nice )?dogzilla-gait \w[^`]*)`", text.replace("\n", " "))


def parser_of(parser, argv):
    """The argparse parser of ``argv``'s sub-command (``bench`` takes one more word)."""
    sub = parser._subparsers._group_actions[0].choices[argv[0]]
    if argv[0] == "bench":
        sub = sub._subparsers._group_actions[0].choices[argv[1]]
    return sub


# README.md's own commands are checked by tests/test_cli.py.
@pytest.mark.parametrize("page", [p for p in DOC_FILES if p != README], ids=rel)
def test_every_command_a_page_shows_parses(page):
    """A concrete command parses as written; a synopsis ([...], a|b) names only options
    that exist."""
    parser = cli.build_parser()
    wrong = []
    for line in shown_commands(page):
        argv = shlex.split(line.removeprefix("nice "))[1:]
        if len(argv) <= (2 if argv[0] == "bench" else 1):  # a command named, not run
            if argv[0] != "bench" and argv[0] not in cli.COMMANDS:
                wrong.append(f"{line}: no such command")
            elif argv[0] == "bench" and argv[1:] and argv[1] not in cli.BENCHES:
                wrong.append(f"{line}: no such bench target")
            continue
        if any(c in line for c in "[]|"):
            known = set(parser_of(parser, argv)._option_string_actions)
            unknown = set(re.findall(r"(--[a-z][a-z-]*)", line)) - known
            if unknown:
                wrong.append(f"{line}: no option {sorted(unknown)}")
            continue
        try:
            parser.parse_args(argv)
        except SystemExit:
            wrong.append(f"{line}: does not parse")
    assert not wrong, f"{rel(page)}:\n" + "\n".join(wrong)
