"""The documentation a newcomer reads first stays short and its commands stay true.

- README.md stays under 10 kB (issue 22: it is the front page, the detail lives in docs/).
- Every ``finger3d ...`` command line of README.md and docs/CLI.md (code-block lines and inline
  code spans) parses with that command's own argparse parser: an unknown command, an unknown
  flag, a bad choice or a missing required option fails. Nothing is run: the arguments are only
  parsed, and ``--help`` is asked of each command. Placeholders in capitals (``DIR``, ``N``) are
  replaced by a value of the option's type; ``[optional]`` brackets are dropped and of
  ``a|b`` alternatives the first is taken.
- ``python -m finger3d`` behaves like the ``finger3d`` command.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import re
import shlex
import subprocess
import sys
from functools import lru_cache
from pathlib import Path

import pytest

from finger3d import cli

ROOT = Path(__file__).resolve().parent.parent
DOCS = (ROOT / "README.md", ROOT / "docs" / "CLI.md")
README_LIMIT = 10_000  # bytes

_START = re.compile(r"^(?:\$\s+)?(?:\.venv/bin/)?(?:python3? -m )?finger3d(?=\s|$)")
_PLACEHOLDER = re.compile(r"^[A-Z][A-Z0-9_]*$")


def test_readme_is_short():
    size = (ROOT / "README.md").stat().st_size
    assert size <= README_LIMIT, (
        f"README.md is {size} bytes, above {README_LIMIT}: move detail to docs/ and link it")


def _code_lines(text: str):
    """(line number, text) of the lines inside fenced code blocks."""
    fenced = False
    for no, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced:
            yield no, line


def _spans(text: str):
    """(line number, text) of the inline code spans outside fenced blocks."""
    fenced = False
    for no, line in enumerate(text.splitlines(), 1):
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if not fenced:
            for m in re.finditer(r"`([^`]+)`", line):
                yield no, m.group(1)


def documented_commands(path: Path) -> list[tuple[str, str]]:
    """("file:line", command text after ``finger3d``) for every documented command line."""
    text = path.read_text(encoding="utf-8")
    found = []
    for no, raw in [*_code_lines(text), *_spans(text)]:
        line = raw.replace("\\|", "|")
        # a code-block line may hold several commands: `a ; b`, `a && b`
        for part in re.split(r"\s;\s|\s;$|\s&&\s", line):
            part = re.sub(r"\s+#.*$", "", part.strip())   # trailing shell comment
            m = _START.match(part)
            if m:
                found.append((f"{path.name}:{no}", part[m.end():].strip()))
    return found


ALL = [c for p in DOCS for c in documented_commands(p)]


def test_docs_have_commands():
    names = {shlex.split(c)[0] for _, c in ALL if c}
    assert {"run", "batch", "app", "eval-recon"} <= names, names


@lru_cache(maxsize=None)
def _subparser(command: str) -> argparse.ArgumentParser:
    parser = cli.build_parser(only=command)
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert command in sub.choices, f"no command {command!r} (known: {sorted(cli.COMMANDS)})"
    return sub.choices[command]


def _fill_placeholders(parser: argparse.ArgumentParser, tokens: list[str]) -> list[str]:
    """Replace capitalised placeholders by a value the option's type accepts."""
    out = []
    action = None
    for tok in tokens:
        if tok.startswith("-"):
            action = parser._option_string_actions.get(tok.split("=", 1)[0])
            out.append(tok)
            continue
        if _PLACEHOLDER.match(tok) and action is not None:
            if action.choices:
                tok = str(next(iter(action.choices)))
            elif action.type in (int, float):
                tok = "1"
        out.append(tok)
    return out


def check_command(line: str) -> str | None:
    """None when ``finger3d <line>`` parses, else why not (nothing is run)."""
    line = line.replace("[", " ").replace("]", " ")
    try:
        tokens = shlex.split(line)
    except ValueError as err:
        return f"cannot split: {err}"
    tokens = [t.split("|")[0] if "|" in t else t for t in tokens if t != "..."]
    if not tokens:
        return "no command"
    command, rest = tokens[0], tokens[1:]
    if command.startswith("-"):
        top = cli.build_parser(only="")
        return None if command in top._option_string_actions else f"unknown option {command}"
    if command not in cli.COMMANDS:
        return f"unknown command {command!r}"
    parser = _subparser(command)
    rest = _fill_placeholders(parser, rest)
    if {"-h", "--help"} & set(rest):
        return None
    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err):
            _, unknown = parser.parse_known_args(rest)
    except SystemExit:
        return err.getvalue().strip().splitlines()[-1]
    if unknown:
        return f"unknown arguments {unknown}"
    return None


def _mention(line: str) -> bool:
    """A bare `finger3d NAME` in prose names a command; it is not a full command line."""
    return len(line.split()) <= 1


@pytest.mark.parametrize("where,line", ALL, ids=[f"{w} {c[:40]}" for w, c in ALL])
def test_documented_command_parses(where, line):
    first = line.split()[0] if line.split() else ""
    if not re.match(r"^(-|[a-z][a-z0-9-]*$)", first):
        pytest.skip(f"not a command line (e.g. the error format): {line!r}")
    if _mention(line) and not first.startswith("-"):
        assert first in cli.COMMANDS, f"{where}: unknown command {first!r}"
        return
    problem = check_command(line)
    assert problem is None, f"{where}: `finger3d {line}`: {problem}"


@pytest.mark.parametrize("command", sorted({shlex.split(c)[0] for _, c in ALL if c
                                            and shlex.split(c)[0] in cli.COMMANDS}))
def test_documented_command_help(command):
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        _subparser(command).parse_args(["--help"])
    assert exc.value.code == 0
    assert f"usage: finger3d {command}" in out.getvalue()


def test_checker_rejects_bad_lines():
    """The check is real: unknown flags, commands, choices and missing options fail."""
    assert check_command("run photo.png --out out/ --unwarp ellipsoidal") is None
    assert check_command("run photo.png --out out/ --no-such-flag") is not None
    assert check_command("run photo.png") is not None                   # --out is required
    assert check_command("run photo.png --out out/ --start nowhere") is not None
    assert check_command("no-such-command --out out/") is not None
    assert check_command("batch photos/ --out DIR --workers N") is None  # placeholders


def test_python_m_finger3d_is_the_command():
    def run(*args):
        return subprocess.run([sys.executable, "-m", "finger3d", *args], capture_output=True,
                              text=True, timeout=60, cwd=ROOT)

    version = run("--version")
    assert version.returncode == 0 and version.stdout.startswith("finger3d "), version.stderr
    helped = run("run", "--help")
    assert helped.returncode == 0, helped.stderr
    assert helped.stdout.split() == _help_text("run").split()   # same text, any width
    bad = run("run", "photo.png")                                        # missing --out
    assert bad.returncode == 2 and "--out" in bad.stderr


def _help_text(command: str) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
        _subparser(command).parse_args(["--help"])
    return out.getvalue()


LINKED = (ROOT / "README.md", ROOT / "docs" / "results.md", ROOT / "docs" / "history.md",
          ROOT / "assets" / "weights" / "MODEL_CARD.md", ROOT / "tools" / "README.md",
          ROOT / "tools" / "experiments" / "README.md")


@pytest.mark.parametrize("doc", LINKED, ids=[str(p.relative_to(ROOT)) for p in LINKED])
def test_relative_links_resolve(doc):
    """Every relative Markdown link and image of the newcomer's docs points at a file."""
    missing = []
    for target in re.findall(r"\]\(([^)\s]+)\)", doc.read_text(encoding="utf-8")):
        if re.match(r"^[a-z]+:", target) or target.startswith("#"):
            continue
        if not (doc.parent / target.split("#")[0]).exists():
            missing.append(target)
    assert not missing, f"{doc.name}: broken links {missing}"
