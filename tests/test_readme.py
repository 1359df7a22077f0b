"""The README's two commands: pasted as written they set up and run; CI runs the second. And
the README with docs/ as one manual (issue 28): every relative link resolves, down to its
#anchor, and every ``flexobs ...`` command line shown parses with the command's own parser."""

from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def _two_commands() -> list[str]:
    text = (REPO / "README.md").read_text()
    section = text.split("## The two commands", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```sh\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 2, "the section must hold exactly two ```sh blocks"
    commands = [b.strip() for b in blocks]
    for c in commands:
        assert "\n" not in c, f"one command per block, one line: {c!r}"
    return commands


def test_first_command_is_an_install_step_then_flexobs_demo():
    first, _ = _two_commands()
    install, sep, job = first.partition(" && ")
    assert sep and job == "flexobs demo", first
    assert re.fullmatch(r"python3 -m pip install (-e )?\S+", install), install


def test_second_command_is_a_line_of_ci_run():
    _, second = _two_commands()
    lines = [ln.strip() for ln in (REPO / ".ci" / "run").read_text().splitlines()]
    assert second in lines, "CI must run exactly the README's test command"


def test_the_docs_dask_environment_is_the_local_cluster_s():
    from flexobs.batch.runner import quiet_dask_environ

    text = (REPO / "docs" / "sweeps.md").read_text()
    block = text.split("export DASK_", 1)[1].split("```", 1)[0]
    assigned = dict(re.findall(r"(DASK_\w+)=(\S+)", "DASK_" + block))
    assert assigned == quiet_dask_environ()


# ------------------------------------------------------------------ links and command lines

_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", flags=re.S | re.M)


def _prose(text: str) -> str:
    """The page without its fenced blocks and inline code (links there are not links)."""
    return re.sub(r"`[^`\n]*`", "", _FENCE.sub("", text))


def _anchors(page: Path) -> set[str]:
    """GitHub's anchors of the page's headings: lower case, punctuation dropped, spaces to
    hyphens, a repeated one numbered -1, -2, ..."""
    anchors: set[str] = set()
    seen: dict[str, int] = {}
    for line in _FENCE.sub("", page.read_text()).splitlines():
        m = re.match(r"#{1,6} (.+)", line)
        if not m:
            continue
        title = re.sub(r"\[([^]]*)\]\([^)]*\)", r"\1", m.group(1)).replace("`", "")
        slug = "".join(c for c in title.strip().lower() if c.isalnum() or c in " -_")
        slug = slug.replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def _links(page: Path) -> list[str]:
    return re.findall(r"!?\[[^]]*\]\(([^)\s]+)\)", _prose(page.read_text()))


def test_every_relative_link_and_anchor_resolves():
    broken = []
    count = 0
    for page in PAGES:
        for target in _links(page):
            if re.match(r"[a-z]+:", target):  # https:, mailto: ... are not checked here
                continue
            count += 1
            path, _, anchor = target.partition("#")
            dest = (page.parent / path).resolve() if path else page
            if not dest.exists():
                broken.append(f"{page.name}: {target} (no such file)")
            elif anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
                broken.append(f"{page.name}: {target} (no heading #{anchor})")
    assert count >= 20, "the pages link into each other"
    assert broken == []


def test_a_wrong_anchor_or_file_is_found(tmp_path):
    """The check above can fail: a missing heading and a missing file are both reported."""
    page = tmp_path / "p.md"
    page.write_text("# A title, with `code`\n\n[x](#a-title-with-code) [y](#nope) [z](q.md)\n")
    assert _anchors(page) == {"a-title-with-code"}
    assert _links(page) == ["#a-title-with-code", "#nope", "q.md"]


def _command_lines(text: str) -> tuple[list[str], list[str]]:
    """(complete command lines, entries to check by their options) of ``flexobs ...`` in a
    page. Complete: every line of a ```sh block and every ``$ `` line of another block,
    continuation lines joined, split at ``&&``, ``|`` and ``;``. By their options: each entry
    of a ```text block (the synopsis: options in [brackets], an entry's continuation lines
    indented) and each inline code span, which may be a fragment (`flexobs design --json`)."""
    complete, by_options = [], []
    for lang, body in _FENCE.findall(text):
        body = body.replace("\\\n", " ")
        if lang == "text":
            by_options += re.split(r"\n(?=flexobs )", body.strip())
            continue
        for line in body.splitlines():
            line = line.strip()
            if lang not in ("sh", "bash") and not line.startswith("$ "):
                continue  # a block of output
            for part in re.split(r"&&|\|\||;|\|", line.removeprefix("$ ")):
                if part.strip().startswith("flexobs "):
                    complete.append(part.strip())
    by_options += re.findall(r"`(flexobs [^`\n]*)`", _FENCE.sub("", text))
    return complete, by_options


def _subparser(argv: list[str]) -> tuple[argparse.ArgumentParser, list[str]]:
    """The (sub)parser of a command line and the words after its subcommands."""
    from flexobs.cli.app import build_parser

    parser = build_parser()
    words = list(argv)
    while words:
        actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not actions or words[0] not in actions[0].choices:
            break
        parser = actions[0].choices[words.pop(0)]
    return parser, words


def _parse_error(line: str) -> str | None:
    from flexobs.cli.app import build_parser

    argv = shlex.split(line, comments=True)[1:]
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(argv)
    except SystemExit as exc:
        if exc.code != 0 or "--help" not in argv:
            return f"{line}: {err.getvalue().strip()}"
    return None


def _synopsis_error(entry: str) -> str | None:
    words = entry.split()[1:]
    parser, rest = _subparser(words)
    if parser.prog == "flexobs" and words not in ([], ["--help"]):
        return f"{entry.splitlines()[0]}: no such command"
    known = {o for a in parser._actions for o in a.option_strings}
    unknown = sorted(set(re.findall(r"--[a-z][a-z0-9-]*", " ".join(rest))) - known)
    return f"{parser.prog}: unknown options {unknown}" if unknown else None


def test_every_flexobs_command_line_shown_parses():
    """Each complete ``flexobs ...`` line shown parses with the CLI's parser (in process, no
    command runs); each synopsis entry and inline span names a command and only options it
    has."""
    problems, count = [], 0
    for page in PAGES:
        complete, synopsis = _command_lines(page.read_text())
        count += len(complete) + len(synopsis)
        problems += [f"{page.name}: {e}" for e in map(_parse_error, complete) if e]
        problems += [f"{page.name}: {e}" for e in map(_synopsis_error, synopsis) if e]
    assert count >= 30
    assert problems == []


@pytest.mark.parametrize(
    "line",
    [
        "flexobs simulate build/flexobs-fmi3.ssp --no-such-option",
        "flexobs design --model 9 --observer kalman",
        "flexobs no-such-command",
    ],
)
def test_a_command_line_that_does_not_parse_is_found(line):
    assert _parse_error(line) is not None


def test_a_synopsis_with_an_unknown_option_is_found():
    assert _synopsis_error("flexobs build [--out DIR] [--no-such-flag]") is not None
    assert _synopsis_error("flexobs build [--out DIR] [--jobs N]") is None
