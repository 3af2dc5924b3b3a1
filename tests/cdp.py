"""A headless Chromium driven through the DevTools protocol (for the browser tests).

Debian's Chromium (``apt-get install chromium``), started with its software rasteriser
(SwiftShader through ANGLE) and the flags that keep it off the network; pages are loaded and
photographed over one DevTools WebSocket (the ``websockets`` package), so a test can wait for a
page with a real wait instead of a virtual time budget.
"""

from __future__ import annotations

import base64
import contextlib
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

CANDIDATES = ("/usr/lib/chromium/chromium", "/usr/bin/chromium", "/usr/bin/chromium-browser")
FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-quic", "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio")


def executable() -> str | None:
    for c in CANDIDATES:
        if os.access(c, os.X_OK):
            return c
    return shutil.which("chromium")


class Browser:
    """One headless Chromium with one page; ``with Browser(1600, 1000) as b: b.goto(url); b.png()``."""

    def __init__(self, width: int = 1600, height: int = 1000):
        self.width, self.height = width, height

    def __enter__(self) -> "Browser":
        from websockets.sync.client import connect

        exe = executable()
        if exe is None:
            raise FileNotFoundError("no Chromium (apt-get install chromium)")
        self.profile = tempfile.mkdtemp(prefix="afismc-chromium-")
        self.proc = subprocess.Popen([exe, *FLAGS, f"--user-data-dir={self.profile}", "--remote-debugging-port=0",
                                      f"--window-size={self.width},{self.height}", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        url = None
        t0 = time.monotonic()
        while url is None and time.monotonic() - t0 < 60:
            line = self.proc.stderr.readline()
            m = re.search(r"DevTools listening on (ws://\S+)", line)
            if m:
                url = m.group(1)
            elif not line and self.proc.poll() is not None:
                raise RuntimeError("Chromium exited before its DevTools opened")
        if url is None:
            raise RuntimeError("Chromium's DevTools did not open within 60 s")
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(connect(url, max_size=None, open_timeout=30))
        self._id = 0
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height, deviceScaleFactor=1,
                  mobile=False, session=True)
        return self

    def call(self, method: str, session: bool = False, timeout: float = 60.0, **params) -> dict:
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        self.ws.send(json.dumps(msg))
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            reply = json.loads(self.ws.recv(timeout=timeout))
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
        raise TimeoutError(method)

    def goto(self, url: str) -> None:
        self.call("Page.navigate", url=url, session=True)

    def png(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png", session=True)["data"])

    def __exit__(self, *exc) -> None:
        try:
            self._stack.close()
        except Exception:          # the browser may already be gone; it is stopped below either way
            pass
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        shutil.rmtree(self.profile, ignore_errors=True)


def save(png: bytes, path: Path) -> Path:
    Path(path).write_bytes(png)
    return Path(path)
