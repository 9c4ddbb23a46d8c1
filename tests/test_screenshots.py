"""The README's and docs/recordings.md's pictures: the size make screenshots writes, and not
older than the code that draws them (docs/images/SOURCES.json, tools/screenshots.py)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import re
import struct
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ROOT / "docs" / "images" / "SOURCES.json"


@pytest.fixture(scope="module")
def screenshots():
    """tools/screenshots.py as a module (it is a script, not part of the package)."""
    spec = importlib.util.spec_from_file_location("screenshots", ROOT / "tools" / "screenshots.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def png_size(path: Path) -> tuple[int, int]:
    """Width and height from a PNG's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", head[16:24])


def pictures(document: Path) -> list[str]:
    """The docs/images pictures a Markdown document shows, by file name."""
    return re.findall(r"\]\((?:docs/)?images/([^)]+\.png)\)", document.read_text())


def test_the_readme_opens_on_a_recording_and_two_report_figures() -> None:
    readme = (ROOT / "README.md").read_text()
    top = readme[: readme.index("\n## ", readme.index("\n## ") + 1)]  # up to the 2nd section
    shown = re.findall(r"docs/images/([^)]+\.png)", top)
    assert "recording-tracking.png" in shown
    assert sum(name.startswith("report-figure") for name in shown) >= 2


def test_every_picture_is_one_make_screenshots_draws_at_its_size(screenshots) -> None:
    drawn = {shot.image for shot in screenshots.SHOTS} | set(screenshots.REPORT_FIGURES)
    drawn.add("report.png")
    shown = set(pictures(ROOT / "README.md")) | set(pictures(ROOT / "docs" / "recordings.md"))
    assert shown == drawn  # no picture shown that the tool does not redraw, none left unshown
    for name in shown:
        path = ROOT / "docs" / "images" / name
        assert png_size(path) == (screenshots.WIDTH, screenshots.HEIGHT), name


def test_pictures_are_not_older_than_the_code_that_draws_them(screenshots) -> None:
    """SOURCES.json holds the hash of every drawing input when the pictures were made; a changed
    input (or a picture replaced by hand) means: run make screenshots."""
    record = json.loads(SOURCES.read_text())
    stale = [
        name
        for name, digest in screenshots.drawing_hashes().items()
        if record["drawing_inputs"].get(name) != digest
    ]
    assert not stale, f"docs/images are older than {', '.join(stale)}: run make screenshots"
    for name, digest in record["images"].items():
        image = ROOT / "docs" / "images" / name
        assert hashlib.sha256(image.read_bytes()).hexdigest() == digest, (
            f"docs/images/{name} is not the picture make screenshots drew"
        )
    assert set(record["images"]) == {p.name for p in (ROOT / "docs" / "images").glob("*.png")}
