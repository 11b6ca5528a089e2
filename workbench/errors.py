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


#: exit code of a usage error
EXIT_USAGE = 2
