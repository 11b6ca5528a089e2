"""The labs, by number: each a module of this package with its :class:`~workbench.labs.types.Lab`."""

from __future__ import annotations

from workbench.errors import UsageError
from workbench.labs import lab1, lab2, lab3, lab4, lab5
from workbench.labs.types import Lab

LABS: dict[int, Lab] = {lab.number: lab for lab in (lab1.LAB, lab2.LAB, lab3.LAB, lab4.LAB, lab5.LAB)}


def get(number: int) -> Lab:
    """Lab ``number``; a one-line :class:`UsageError` naming the labs there are."""
    try:
        return LABS[int(number)]
    except (KeyError, ValueError, TypeError):
        raise UsageError(f"lab {number!r} does not exist: the labs are {', '.join(map(str, LABS))} "
                         "(workbench lab list)") from None
