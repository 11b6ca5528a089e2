"""One exception root: every error the workbench raises on purpose derives from :class:`WorkbenchError`.

The CLI catches :class:`UsageError` (and its subclasses) as bad input: one line on stderr,
exit code 2.  Other :class:`WorkbenchError` subclasses are conditions of a run (a singular
hierarchy, say) that the episode records as a status rather than a crash.
"""

from __future__ import annotations


class WorkbenchError(Exception):
    """The root of the workbench's own exceptions."""


class UsageError(WorkbenchError, ValueError):
    """Bad user input (a value, a file, a reference); reported as one line, exit code 2."""


class ScenarioError(UsageError):
    """A scenario value is out of range or of the wrong type (one-line message)."""


class ReferenceProtocolError(UsageError):
    """A reference could not be loaded or returned something outside the protocol."""


def one_line(exc: BaseException, *, typed: bool = True, where: bool = False) -> str:
    """An exception on one line: ``Type: message`` (``typed=False``: the message alone, or the type where it
    has none), with ``where`` the file and line it was raised at: ``Type: message (file.py:12)``."""
    import traceback
    from pathlib import Path

    msg = " ".join(str(exc).split())
    text = (f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__) if typed else msg or type(exc).__name__
    tb = traceback.extract_tb(exc.__traceback__) if where else []
    return f"{text} ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else text


#: exit code of a usage error
EXIT_USAGE = 2
