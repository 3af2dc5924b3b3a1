"""A picture of a recording: the Rerun viewer run headless (software Vulkan), one screenshot."""

from __future__ import annotations

import shutil
import socket
import sys
import time
import warnings
from pathlib import Path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rerun_executable() -> str:
    """The ``rerun`` CLI next to this interpreter (the venv's), else the one on PATH."""
    here = Path(sys.executable).with_name("rerun")
    if here.exists():
        return str(here)
    found = shutil.which("rerun")
    if not found:
        raise FileNotFoundError("the rerun CLI (from rerun-sdk) is not installed")
    return found


def screenshot(rrd: str | Path, png: str | Path, time_s: float | None = None, settle_s: float = 2.0) -> Path:
    """Open ``rrd`` in a headless viewer, put the time cursor at ``time_s`` (s; default the end)
    and save the whole viewer as ``png``.  Needs a Vulkan driver (Debian: mesa-vulkan-drivers)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        from rerun.experimental import ViewerClient

    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    viewer = ViewerClient.spawn(headless=True, port=_free_port(), hide_welcome_screen=True,
                                executable_path=rerun_executable())
    try:
        viewer.open(str(Path(rrd).resolve()))
        time.sleep(settle_s)                 # the first chunks arrive before the rest
        state = viewer.get_state()
        tl = state.recordings[0].timelines[0]
        t_ns = (tl.end or 0) if time_s is None else int(round(time_s * 1e9))
        viewer.set_time(tl.name, duration=t_ns * 1e-9, play_state="paused")
        time.sleep(settle_s)
        viewer.save_screenshot(str(png.resolve()))
    finally:
        viewer.quit()
    return png
