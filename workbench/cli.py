"""The ``workbench`` command line.

Each subcommand lives in ``workbench/commands/<name>.py`` with ``add_parser(subparsers)`` and
``run(args) -> int``; :data:`COMMANDS` lists them.  Bad input gives one line on stderr naming
the bad value and what is allowed, and exit code 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import NoReturn

#: preferred order in --help; any other module in workbench/commands/ is added after these
COMMAND_ORDER = ("compare", "simulate", "validate", "optimize", "train", "view")
EXIT_USAGE = 2


class UsageError(Exception):
    """Bad user input; reported as one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2."""

    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)


def commands() -> list[str]:
    """The subcommand modules in ``workbench/commands/`` (each has ``add_parser``)."""
    import pkgutil

    import workbench.commands as pkg

    found = {m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name != "common"}
    return [n for n in COMMAND_ORDER if n in found] + sorted(found - set(COMMAND_ORDER))


def build_parser() -> Parser:
    parser = Parser(prog="workbench", description="Swing-up workbench: a cable-suspended aerial "
                    "manipulator under a hierarchical whole-body controller, with swappable references.")
    from workbench import __version__
    parser.add_argument("--version", action="version", version=f"workbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for name in commands():
        importlib.import_module(f"workbench.commands.{name}").add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from workbench.reference import ReferenceProtocolError
    from workbench.scenario import ScenarioError
    try:
        return int(args.func(args) or 0)
    except (UsageError, ScenarioError, ReferenceProtocolError) as exc:
        sys.stderr.write(f"workbench {args.command}: error: {exc}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write(f"workbench {args.command}: interrupted; nothing half-written was kept\n")
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
