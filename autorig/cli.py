"""The ``autorig`` command line: one subcommand per module in :mod:`autorig.commands`.

Each command module defines ``add_parser(subparsers)`` (which registers its parser)
and ``run(args) -> int``. Modules that are not installed yet are simply absent from
the menu, so the CLI works while the package is built piece by piece.
"""
from __future__ import annotations

import argparse
import importlib
import os
import sys

from autorig.errors import AutorigError, one_line

#: Subcommand modules under ``autorig.commands``, in menu order.
COMMANDS: tuple[str, ...] = ("info", "pose", "rig", "demo", "animate", "view")


def _available_commands() -> list:
    mods = []
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"autorig.commands.{name}")
        except ModuleNotFoundError as e:
            # Only "this command module does not exist" is skipped; a module that exists
            # but fails to import its own dependencies is a bug worth seeing.
            if e.name == f"autorig.commands.{name}":
                continue
            raise
        mods.append(mod)
    return mods


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="autorig",
        description="Rig a 3D bipedal character in an arbitrary pose (22-joint Mixamo skeleton).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _available_commands():
        before = set(sub.choices)
        ret = mod.add_parser(sub)
        # Bind each parser the module added to its run(); modules need not do it themselves.
        added = [sub.choices[n] for n in sub.choices if n not in before]
        if isinstance(ret, argparse.ArgumentParser) and ret not in added:
            added.append(ret)
        for p in added:
            if p.get_default("_run") is None:
                p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    run = getattr(args, "_run", None)
    if run is None:
        parser.error(f"command {args.command!r} has no handler")
    try:
        return int(run(args) or 0)
    except AutorigError as e:
        print(f"autorig: error: {one_line(e)}", file=sys.stderr)
        return 1
    except (OSError, ValueError) as e:
        # Unreadable paths and malformed files surface as these from the readers we call.
        print(f"autorig: error: {one_line(e)}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("autorig: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug, not bad input: still one line, with a way to see more
        if os.environ.get("AUTORIG_DEBUG"):
            raise
        print(f"autorig: internal error: {type(e).__name__}: {one_line(e)} (set AUTORIG_DEBUG=1 for the traceback)",
              file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
