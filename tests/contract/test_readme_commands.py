"""Every `rssiloc` command in README.md, docs/*.md and deploy/README.md parses and passes its command's own flag checks
(issue 26 item 4): the shell blocks are read, continuation lines joined, shell variables set in the block expanded,
each `rssiloc ...` segment (also after a pipe) handed to its command's parser and `check` exactly as `main` would,
without opening a session. Placeholders a user fills in (GCS_ADDRESS, CH,LAT,LON, SOURCE, `...`) are given sample
values; a check that fails only because a file the command names does not exist here is accepted (the files are the
user's: a fence, a recording)."""

from __future__ import annotations

import argparse
import importlib
import re
import shlex
from pathlib import Path

import pytest

from rssiloc.services.cli import COMMANDS

REPO = Path(__file__).resolve().parents[2]
DOCS = [REPO / "README.md", REPO / "deploy" / "README.md", *sorted((REPO / "docs").glob("*.md"))]
PLACEHOLDERS = {"GCS_ADDRESS": "127.0.0.1", "CH,LAT,LON": "0,40.8,29.3", " ... ": " ",
                "SOURCE": "--rtl-power - --channel 0=433.92M:25k"}


def shell_blocks(text: str) -> list[str]:
    """The fenced blocks tagged sh, bash or shell (or untagged blocks whose lines start with a command)."""
    return re.findall(r"^```(?:sh|bash|shell)?\n(.*?)^```", text, flags=re.M | re.S)


def commands_in(block: str) -> list[str]:
    """Each `rssiloc ...` command line of a block: comments cut, continuations joined, variables expanded."""
    variables: dict[str, str] = {}
    out: list[str] = []
    for raw in block.replace("\\\n", " ").splitlines():
        line = raw.split("  #", 1)[0].strip()
        if line.startswith("#") or not line:
            continue
        assign = re.fullmatch(r"(\w+)=(['\"])(.*)\2", line)
        if assign:
            variables[assign.group(1)] = assign.group(3)
            continue
        for segment in re.split(r"\s(?:\||&&|;|&)\s", line):
            segment = segment.strip()
            if re.match(r"(?:\.venv/bin/)?rssiloc [a-z-]+(?:\s|$)", segment):  # not output such as "rssiloc demo:"
                for k, v in variables.items():
                    segment = segment.replace(f"${k}", v).replace(f"${{{k}}}", v)
                for k, v in PLACEHOLDERS.items():
                    segment = segment.replace(k, v)
                out.append(segment)
    return out


def documented() -> list[tuple[str, str]]:
    found = [(doc.relative_to(REPO).as_posix(), cmd) for doc in DOCS for block in shell_blocks(doc.read_text())
             for cmd in commands_in(block)]
    return found


def test_the_docs_hold_commands() -> None:
    cmds = documented()
    assert len(cmds) >= 30, cmds  # the extraction finds the blocks (README and deploy/README)
    assert {c.split()[1] for _doc, c in cmds} >= {"router", "recorder", "estimator", "ingest", "simulate", "planner",
                                                  "sensor", "relay", "replay", "estimate", "report", "view"}


@pytest.mark.parametrize(("doc", "command"), documented(), ids=[f"{d}:{c[:60]}" for d, c in documented()])
def test_documented_command_parses(doc: str, command: str) -> None:
    argv = shlex.split(command)[1:]
    name, rest = argv[0], argv[1:]
    assert name in COMMANDS, f"{doc}: unknown command {name!r} in `{command}`"
    module = importlib.import_module(COMMANDS[name][0])
    parser: argparse.ArgumentParser = module.build_parser()
    try:
        args = parser.parse_args(rest)
    except SystemExit as exc:
        pytest.fail(f"{doc}: `{command}` does not parse (exit {exc.code})")
    check = getattr(module, "check", None)
    if check is None:
        return
    try:
        check(args)
    except (ValueError, argparse.ArgumentTypeError) as exc:
        missing = [a for a in rest if ("/" in a or "." in a) and not a.startswith("-") and str(a) in str(exc)
                   and not (REPO / a).exists() and not Path(a).exists()]
        assert missing, f"{doc}: `{command}` is refused by its checks: {exc}"
