"""The ``workbench`` command line.

Each built-in subcommand is a module of this package with ``add_parser(subparsers)`` and
``run(args) -> int``; a reference package adds its own through the entry-point group
``workbench.commands`` (a module with the same two functions), which is how the baselines
contribute ``optimize`` and ``train`` without ``workbench`` importing them.  Bad input gives
one line on stderr naming the bad value and what is allowed, and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from importlib.metadata import entry_points
from types import ModuleType
from typing import NoReturn

from workbench.errors import EXIT_USAGE, UsageError

#: the built-in subcommands, in the order of --help
BUILTIN_COMMANDS = ("compare", "simulate", "validate", "view")
#: where packages register further subcommands
COMMAND_GROUP = "workbench.commands"
#: preferred order in --help of the contributed ones (any other follows, sorted)
CONTRIBUTED_ORDER = ("optimize", "train")

__all__ = ["main", "build_parser", "Parser", "UsageError", "EXIT_USAGE", "command_modules"]


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def command_modules() -> list[tuple[str, ModuleType | str]]:
    """``(name, module)`` of every subcommand; a contributed one that cannot be imported gives its error."""
    out: list[tuple[str, ModuleType | str]] = [
        (name, importlib.import_module(f"workbench.cli.{name}")) for name in BUILTIN_COMMANDS]
    eps = {ep.name: ep for ep in entry_points(group=COMMAND_GROUP) if ep.name not in BUILTIN_COMMANDS}
    order = [n for n in CONTRIBUTED_ORDER if n in eps] + sorted(set(eps) - set(CONTRIBUTED_ORDER))
    for name in order:
        try:
            out.append((name, importlib.import_module(eps[name].value)))
        except Exception as exc:  # a broken plug-in must not take the whole CLI down
            out.append((name, f"{eps[name].value} cannot be imported: {exc}"))
    return out


def _unavailable(sub: argparse._SubParsersAction, name: str, why: str) -> None:
    def run(args: argparse.Namespace) -> int:
        raise UsageError(f"command {name!r} is not available: {why}")

    p = sub.add_parser(name, help=f"(unavailable: {why})")
    p.set_defaults(func=run)


def build_parser() -> Parser:
    parser = Parser(prog="workbench", description="Swing-up workbench: a cable-suspended aerial "
                    "manipulator under a hierarchical whole-body controller, with swappable references.")
    from workbench import __version__
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for name, module in command_modules():
        if isinstance(module, str):
            _unavailable(sub, name, module)
        else:
            module.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except UsageError as exc:
        sys.stderr.write(f"workbench {args.command}: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write(f"workbench {args.command}: interrupted; nothing half-written was kept\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
