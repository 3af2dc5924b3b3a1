"""``afismc view --web`` in a real browser: a fresh ramp run served by the CLI, loaded in headless
Chromium (software rasteriser) through the DevTools protocol, photographed, and judged by the
pixels of the regions where the blueprint puts the arms and the plots.

Skipped only where Chromium is not installed (``make chromium`` installs Debian's; ``.ci/run``
does).  ``AFISMC_SCREENSHOT_DIR=reports`` keeps the screenshot (``make web-screenshot``).
"""

from __future__ import annotations

import io
import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import cdp
import numpy as np
import pytest
from matplotlib.image import imread

ROOT = Path(__file__).resolve().parents[1]
AFISMC = str(Path(sys.executable).with_name("afismc"))

pytestmark = pytest.mark.skipif(cdp.executable() is None,
                                reason="no Chromium here: `make chromium` installs Debian's (apt-get install chromium)")


def regions(png: bytes) -> dict[str, float]:
    """Pixel statistics of the multi-case blueprint's regions (1600 x 1000 page): the arms' grid
    takes the left 3/5 (AFISMC, ISMC top; CTC bottom left; bottom right empty), the three shared
    plots the right 2/5, the time panel the bottom."""
    img = imread(io.BytesIO(png))[..., :3]
    h, w, _ = img.shape
    top, bottom, split = int(0.04 * h), int(0.84 * h), int(0.6 * w)
    mid_y, mid_x = (top + bottom) // 2, split // 2
    red = (img[..., 0] > 0.4) & (img[..., 1] < 0.2) & (img[..., 2] < 0.2)          # the tool's trail
    colourful = (img.max(-1) - img.min(-1)) > 0.3                                     # plotted series
    out = {"AFISMC": red[top:mid_y, :mid_x].sum(), "ISMC": red[top:mid_y, mid_x:split].sum(),
           "CTC": red[mid_y:bottom, :mid_x].sum(), "empty tile": red[mid_y:bottom, mid_x:split].sum()}
    bands = np.linspace(top, bottom, 4).astype(int)
    for i, name in enumerate(("error plot", "torque plot", "angle plot")):
        out[name] = colourful[bands[i]:bands[i + 1], split + 40:].sum()
    return {k: int(v) for k, v in out.items()}


def drawn(stats: dict[str, int]) -> bool:
    """Every arm's trail and every shared plot on screen, and nothing red where no arm is."""
    return (all(stats[c] >= 150 for c in ("AFISMC", "ISMC", "CTC")) and stats["empty tile"] < 20
            and all(stats[p] >= 300 for p in ("error plot", "torque plot", "angle plot")))


@pytest.fixture(scope="module")
def ramp_run(tmp_path_factory):
    """A fresh ramp run from the shipped file, through the CLI, as a user makes it."""
    out = tmp_path_factory.mktemp("web")
    r = subprocess.run([AFISMC, "run", str(ROOT / "experiments/ramp.toml"), "--out", str(out), "--no-plots"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    return out / "ramp"


def _lines(proc: subprocess.Popen) -> queue.Queue:
    q: queue.Queue = queue.Queue()

    def pump():
        for line in proc.stdout:
            q.put(line)
        q.put(None)
    threading.Thread(target=pump, daemon=True).start()
    return q


def _url(q: queue.Queue, timeout_s: float) -> tuple[str, list[str]]:
    said, t0 = [], time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        try:
            line = q.get(timeout=1)
        except queue.Empty:
            continue
        if line is None:
            break
        said.append(line)
        m = re.search(r"^open (http://127\.0\.0\.1:\d+/\?url=\S+)$", "".join(said), re.M)
        if m and "Ctrl-C stops the viewer" in line:
            return m.group(1), said
    raise AssertionError("afismc view --web printed no URL:\n" + "".join(said))


def _wait_for(browser: cdp.Browser, timeout_s: float) -> tuple[bytes, dict]:
    """Screenshots until the recording is drawn and the picture has settled (two alike in a row)."""
    last, stats, t0 = None, {}, time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        time.sleep(1.0)
        png = browser.png()
        stats = regions(png)
        if drawn(stats) and last == stats:
            return png, stats
        last = stats
    raise AssertionError(f"the recording was not drawn within {timeout_s:g} s; last regions: {stats}")


@pytest.mark.slow          # a real browser drawing the run: about 100 s on 2 cores (make test-long)
def test_view_web_shows_the_ramp_run_in_a_real_browser(ramp_run, tmp_path):
    proc = subprocess.Popen([AFISMC, "view", "--web", str(ramp_run)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=dict(os.environ, COLUMNS="200"))
    lines = _lines(proc)
    try:
        url, said = _url(lines, 120)
        text = "".join(said)
        assert "3 cases side by side (AFISMC, ISMC, CTC)" in text
        assert "ssh -N -L" in text                                   # how to reach it from elsewhere
        port = int(re.match(r"http://127\.0\.0\.1:(\d+)/", url).group(1))
        with cdp.Browser(1600, 1000) as browser:
            browser.goto(f"http://127.0.0.1:{port}/?renderer=webgl")        # no recording: the welcome page
            time.sleep(5)
            welcome = regions(browser.png())
            assert not drawn(welcome), welcome                            # the check can fail
            browser.goto(url + "&renderer=webgl")
            png, stats = _wait_for(browser, 120)
        shot = cdp.save(png, tmp_path / "ramp_web_viewer.png")
        if os.environ.get("AFISMC_SCREENSHOT_DIR"):
            shutil.copy(shot, Path(os.environ["AFISMC_SCREENSHOT_DIR"]) / shot.name)
        assert stats["AFISMC"] > 10 * max(welcome["AFISMC"], 1)
    finally:
        proc.send_signal(signal.SIGINT)                              # Ctrl-C
        proc.wait(timeout=30)
    rest = []
    while (line := lines.get(timeout=10)) is not None:
        rest.append(line)
    rest = "".join(rest)
    assert proc.returncode == 0 and "viewer stopped" in rest, rest
    with pytest.raises(OSError):                                     # and it is gone
        import urllib.request
        urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2)
