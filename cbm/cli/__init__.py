"""The ``cbm`` command line: a front end above the library and the render core.

Each group of commands has its module (:mod:`.capture`, :mod:`.batch`, :mod:`.render`,
:mod:`.rtifiles`, :mod:`.text`, :mod:`.lights`, :mod:`.web`), declared the one way of :mod:`.command`.  Every
command exits 0 on success, 2 with a one-line ``cbm: ...`` message on bad input, and never leaves a
partial output file (all writers are atomic).  Building the parser loads no GL, glfw or imgui;
only ``render``, ``view`` and ``bench --render`` import them, when they run.
"""

from __future__ import annotations

import argparse
import os
import sys

from cbm.cli import batch, capture, lights, render, rtifiles, text, web
from cbm.cli.command import Command, UsageError
from cbm.fitting.core.atomic import os_error_text
from cbm.fitting.core.errors import CbmError

COMMANDS: dict[str, Command] = {
    c.name: c for group in (capture, batch, lights, render, rtifiles, text, web) for c in group.COMMANDS
}

#: options whose values are comma-separated numbers that may start with a minus sign
NUMERIC_LISTS = ("--light", "--camera")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every command, or of command ``only`` alone (what ``main`` parses a known
    command with: each command's parser is a few milliseconds of argparse, twenty of them a tenth
    of a second of every run)."""
    p = argparse.ArgumentParser(
        prog="cbm",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Relightable textures: fit PTM and the component-based model (CBM) from multi-light "
        "photographs, relight them, evaluate them on held-out lights.",
        epilog="example:\n  cbm simulate sponge -o caps/sponge\n  cbm fit caps/sponge/capture.json -o sponge.exr\n"
        "  cbm eval sponge.exr caps/sponge/heldout/heldout.lp",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for command in [COMMANDS[only]] if only in COMMANDS else COMMANDS.values():
        command.add_to(sub)
    return p


def attach_negative_values(argv: list[str]) -> list[str]:
    """``--light -0.3,0,0.95`` -> ``--light=-0.3,0,0.95``: argparse would read the value as an option."""
    out: list[str] = []
    i = 0
    while i < len(argv):
        tok = argv[i]
        nxt = argv[i + 1] if i + 1 < len(argv) else ""
        if tok in NUMERIC_LISTS and nxt[:1] == "-" and nxt[1:2].replace(".", "0").isdigit():
            out.append(f"{tok}={nxt}")
            i += 2
            continue
        out.append(tok)
        i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    argv = attach_negative_values(list(sys.argv[1:] if argv is None else argv))
    args = build_parser(argv[0] if argv else None).parse_args(argv)
    command = COMMANDS[args.command]
    try:
        command.check_outputs(args, input if sys.stdin is not None and sys.stdin.isatty() else None)
        return command.run(args)
    except (CbmError, UsageError) as exc:
        print(f"cbm: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("cbm: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # the reader of stdout went away (cbm info x | head): not an error of ours
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except OSError as exc:  # an input or output path the system refuses: too long, a folder, disk full ...
        print(f"cbm: {os_error_text(exc)}", file=sys.stderr)
        return 2
