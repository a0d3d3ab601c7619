"""The replay viewer: one self-contained HTML page per episode (or pair of episodes).

``replay_html(["runs/a"])`` returns the page; :func:`write_replay` writes it.  The page holds its
JavaScript, CSS and data inline and loads nothing (its Content-Security-Policy forbids any
request), so it can be mailed, archived beside the run or shown in a notebook
(``IPython.display.IFrame("replay.html", 1300, 900)``).  A thin layer over the run directory's
files: it imports nothing from the simulator.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from .. import __version__
from ..io import atomic_write_bytes
from .pack import RunDirError, pack

__all__ = ["RunDirError", "replay_html", "write_replay", "pack"]


def _asset(name: str) -> str:
    return resources.files(__package__).joinpath(name).read_text(encoding="utf-8")


def _escape_script(text: str) -> str:
    # inside <script> only "</" can end the element early; "<!--" could open a comment state
    return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def replay_html(run_dirs: Sequence[str | Path], title: str | None = None) -> str:
    """The replay page for one or two run directories (each with trace.npz and summary.json)."""
    data = pack(list(run_dirs))
    labels = [r["label"] for r in data["runs"]]
    title = title or ("replay: " + "  vs  ".join(labels))
    page = _asset("replay.html")
    js = _asset("replay.js")
    html_title = title.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    # substitute the data last: its text must not be searched for the other placeholders
    page = page.replace("__TITLE__", html_title).replace("__VERSION__", __version__)
    page = page.replace("__LAYOUT__", "one" if len(labels) == 1 else "two")
    head, sep, tail = page.partition("__JS__")
    page = head + js + tail
    head, sep, tail = page.partition("__DATA__")
    payload = json.dumps(data, separators=(",", ":"), allow_nan=False)
    return head + _escape_script(payload) + tail


def write_replay(
    run_dirs: Sequence[str | Path], out: str | Path, title: str | None = None
) -> Path:
    """Write the replay page to ``out`` (atomically) and return its path."""
    out = Path(out)
    atomic_write_bytes(out, replay_html(run_dirs, title).encode("utf-8"))
    return out
