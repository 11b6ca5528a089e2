"""The ``workbench`` command line.

Each built-in subcommand is a module of this package with ``add_parser(subparsers)`` and
``run(args) -> int``; a reference package adds its own through the entry-point group
``workbench.commands`` (a module with the same two functions), which is how the baselines
contribute ``optimize`` and ``train`` without ``workbench`` importing them.  Bad input gives
one line on stderr naming the bad value and what is allowed, and exit code 2.
"""

from __future__ import annotations

import argparse
import difflib
import gc
import importlib
import re
import sys
from importlib.metadata import entry_points
from types import ModuleType
from typing import Any, NoReturn

from workbench.errors import EXIT_USAGE, UsageError

#: the built-in subcommands, in the order of --help
BUILTIN_COMMANDS = ("compare", "sweep", "simulate", "validate", "view", "lab")
#: where packages register further subcommands
COMMAND_GROUP = "workbench.commands"
#: preferred order in --help of the contributed ones (any other follows, sorted)
CONTRIBUTED_ORDER = ("optimize", "train")

__all__ = ["main", "build_parser", "Parser", "UsageError", "EXIT_USAGE", "command_modules"]


#: what argparse may take as a negative number value (its own pattern misses -1e-3, -inf, -nan)
_NEGATIVE_NUMBER = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|infinity|nan)$", re.IGNORECASE)
_INVALID_CHOICE = re.compile(r"invalid choice: '([^']*)' \(choose from (.*)\)$")


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (a "did you mean" for near misses) and exit code 2.

    Option prefixes are not expanded (``allow_abbrev=False``): ``--dur 1`` is refused with
    "did you mean --duration?" rather than silently taken for ``--duration``.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = _NEGATIVE_NUMBER

    def error(self, message: str) -> NoReturn:
        if "arguments are required" in message:  # say first what was not understood (e.g. a mistyped --version)
            known = {s for a in self._actions for s in a.option_strings}
            unknown = [a for a in getattr(self, "_argv", []) if a.startswith("-") and a.partition("=")[0] not in known
                       and not _NEGATIVE_NUMBER.match(a)]
            if unknown:
                message = f"unrecognized arguments: {' '.join(unknown)}{self._suggest(unknown)}; {message}"
        m = _INVALID_CHOICE.search(message)
        if m:
            hint = _close(m.group(1), re.findall(r"'([^']*)'", m.group(2)))
            if hint:
                message += f" (did you mean {hint!r}?)"
        message = " ".join(message.split())
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_USAGE)

    def parse_args(self, args: Any = None, namespace: Any = None) -> argparse.Namespace:  # type: ignore[override]
        self._argv = list(sys.argv[1:] if args is None else args)
        ns, extras = self.parse_known_args(args, namespace)
        if extras:
            parser = self._command_parser(ns) or self
            parser.error(f"unrecognized arguments: {' '.join(extras)}{parser._suggest(extras)}")
        return ns

    def _command_parser(self, ns: argparse.Namespace) -> Parser | None:
        """The subcommand's parser that took the arguments (its options are the ones to suggest)."""
        command = getattr(ns, "command", None)
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction) and command in action.choices:
                return action.choices[command]
        return None

    def _suggest(self, extras: list[str]) -> str:
        options = [s for a in self._actions for s in a.option_strings if s.startswith("--")]
        hints = []
        for word in extras:
            if word.startswith("-"):
                hint = _close(word.partition("=")[0], options)
                if hint:
                    hints.append(f"{word.partition('=')[0]}: did you mean {hint}?")
        return f" ({'; '.join(hints)})" if hints else ""


def _close(word: str, allowed: list[str]) -> str | None:
    """The allowed word ``word`` nearly is: a unique one it begins, else the closest (difflib)."""
    starts = [a for a in allowed if a.startswith(word) and len(word) >= 3]
    if len(starts) == 1:
        return starts[0]
    close = difflib.get_close_matches(word.replace("_", "-"), allowed, n=1, cutoff=0.6)
    return close[0] if close else None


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


def entry() -> None:
    """The ``workbench`` console script: :func:`main`, its return value the exit code.

    The heap is frozen before the exit: the interpreter's final garbage collection would walk
    every object still alive (numba's, matplotlib's, the report's) only to free memory the
    operating system frees anyway; every output is written and closed by then.  Not in
    :func:`main`: a test calling it in-process keeps collecting.
    """
    code = main()
    sys.stdout.flush()
    gc.freeze()
    raise SystemExit(code)


if __name__ == "__main__":  # pragma: no cover
    entry()
