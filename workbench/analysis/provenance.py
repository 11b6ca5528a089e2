"""Where and with what a result was made: project version and commit, packages, machine, date.

One home for every artefact that records its provenance: the comparison (``metrics.json``'s
report page) and a trained policy's ``metadata.json``.
"""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from workbench.paths import PROJECT_ROOT

#: the packages whose versions a result records
PACKAGES = ("mujoco", "numpy", "scipy", "control", "casadi", "gymnasium", "stable-baselines3", "torch",
            "matplotlib", "imageio", "imageio-ffmpeg")


def usable_cpus() -> int:
    """The CPUs this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _git(*args: str) -> str | None:
    try:
        r = subprocess.run(["git", *args], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() if r.returncode == 0 else None


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def package_versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """``python`` and each package's installed version (``not installed`` where it is not)."""
    versions = {"python": platform.python_version()}
    for pkg in packages:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    return versions


def machine() -> dict[str, Any]:
    """Host name, platform, CPU model and the CPUs this process may use."""
    return {"host": platform.node(), "platform": platform.platform(), "cpu": cpu_model(), "cpus": usable_cpus()}


def provenance(controllers: tuple[str, ...] | list[str] | None = None) -> dict[str, Any]:
    """Project version and commit, package versions, machine, date, the command line; with
    ``controllers``, the whole-body controller variants the result was made with."""
    from workbench import __version__

    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    extra = {} if controllers is None else {"controllers": list(controllers)}
    return {
        "project_version": __version__,
        "git_commit": commit or "not available",
        "git_dirty": bool(dirty) if dirty is not None else None,
        "packages": package_versions(),
        "machine": machine(),
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M:%S UTC"),
        "command": " ".join(["workbench", *sys.argv[1:]]) if sys.argv and "workbench" in sys.argv[0] else "",
        **extra,
    }
