"""The docs site builds strictly: every page in the nav, no broken link, the API pages from the docstrings."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
API = ("references", "scenario", "runner", "metrics", "factory", "model")


def test_mkdocs_build_strict(tmp_path: Path) -> None:
    site = tmp_path / "site"
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
        env={**__import__("os").environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert done.returncode == 0, done.stdout + done.stderr
    pages = {p.relative_to(site).parent.as_posix() for p in site.rglob("index.html")}
    for md in (ROOT / "docs").glob("*.md"):
        assert (md.stem if md.stem != "index" else ".") in pages, f"{md.name} is not in the built site"
    for name in API:
        html = (site / "api" / name / "index.html").read_text()
        assert "doc-heading" in html, f"api/{name}: no object rendered from the docstrings"
