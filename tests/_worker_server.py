"""A server module for the process layer's tests (:mod:`workbench.worker`): each job says what the child does."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

_SETUP: Any = None


@dataclass(frozen=True)
class Echo:
    value: Any


@dataclass(frozen=True)
class Sleep:
    seconds: float


@dataclass(frozen=True)
class Exit:
    code: int


@dataclass(frozen=True)
class Kill:
    signum: int


@dataclass(frozen=True)
class Raise:
    message: str


@dataclass(frozen=True)
class Setup:
    """What the child's setup does: sleep first, or fail."""

    sleep_s: float = 0.0
    fail: str = ""


def setup(payload: Any) -> None:
    global _SETUP
    if isinstance(payload, Setup):
        time.sleep(payload.sleep_s)
        if payload.fail:
            raise RuntimeError(payload.fail)
    _SETUP = payload


def handle(job: Any) -> Any:
    if isinstance(job, Echo):
        return (job.value, os.getpid(), _SETUP)
    if isinstance(job, Sleep):
        time.sleep(job.seconds)
        return job.seconds
    if isinstance(job, Exit):
        os._exit(job.code)
    if isinstance(job, Kill):
        os.kill(os.getpid(), job.signum)
        time.sleep(5)
    if isinstance(job, Raise):
        raise ValueError(job.message)
    raise TypeError(f"not a job: {job!r}")


if __name__ == "__main__":
    import importlib

    from workbench.worker import serve

    _self = importlib.import_module(__spec__.name)  # this module by its name, not as __main__

    serve(_self.setup, _self.handle)
