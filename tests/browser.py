"""A headless Chromium for the HTML tests, driven over the DevTools protocol (a websocket).

    with Browser() as b:
        page = b.open(path, "document.querySelectorAll('svg').length", screenshot=png)
        page.problems   # console errors and warnings, uncaught exceptions, failed loads
        page.requests   # every URL the page asked for
        page.value      # the expression's value

The browser is ``$BBS_BROWSER`` or the first of :data:`CANDIDATES` on ``PATH``;
:func:`find_browser` gives ``None`` when there is none, so tests can skip saying why.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")
NO_BROWSER = (
    "no headless browser found: install Chromium (apt-get install -y chromium) or set "
    "BBS_BROWSER to a Chromium binary"
)


def find_browser() -> str | None:
    env = os.environ.get("BBS_BROWSER")
    if env:
        return env if shutil.which(env) or Path(env).is_file() else None
    return next((p for p in map(shutil.which, CANDIDATES) if p), None)


@dataclass
class Page:
    value: Any
    problems: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)


class Browser:
    """One headless Chromium process and one tab, for as long as the ``with`` block."""

    def __init__(self, width: int = 1200, height: int = 900, timeout_s: float = 30.0) -> None:
        self.width, self.height, self.timeout_s = width, height, timeout_s
        self._ids = itertools.count(1)
        self._events: list[dict[str, Any]] = []

    def __enter__(self) -> Browser:
        import websocket  # websocket-client, a test extra

        binary = find_browser()
        if binary is None:
            raise RuntimeError(NO_BROWSER)
        self._dir = tempfile.TemporaryDirectory(prefix="bbs-chromium-")
        profile = Path(self._dir.name)
        self._proc = subprocess.Popen(
            [binary, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--disable-extensions", "--disable-background-networking", "--hide-scrollbars",
             "--remote-debugging-port=0", f"--user-data-dir={profile}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + self.timeout_s
        while not (port_file.exists() and len(port_file.read_text().splitlines()) >= 2):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.__exit__(None, None, None)
                raise RuntimeError(f"{binary} did not start its DevTools endpoint")
            time.sleep(0.05)
        port, path = port_file.read_text().splitlines()[:2]
        try:
            self._ws = websocket.create_connection(
                f"ws://127.0.0.1:{port}{path}", timeout=self.timeout_s, suppress_origin=True
            )
            target = self._call("Target.createTarget", {"url": "about:blank"})["targetId"]
            self._session = self._call("Target.attachToTarget",
                                       {"targetId": target, "flatten": True})["sessionId"]
            for domain in ("Page", "Runtime", "Log", "Network"):
                self._call(f"{domain}.enable", session=True)
            self._call("Emulation.setDeviceMetricsOverride",
                       {"width": self.width, "height": self.height, "deviceScaleFactor": 1,
                        "mobile": False}, session=True)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(
        self, exc: type[BaseException] | None, value: BaseException | None, tb: TracebackType | None
    ) -> None:
        ws = getattr(self, "_ws", None)
        if ws is not None:
            ws.close()
        self._proc.terminate()
        try:
            self._proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._dir.cleanup()  # the browser has exited: its profile can go

    def _call(self, method: str, params: dict[str, Any] | None = None, *,
              session: bool = False) -> dict[str, Any]:  # fmt: skip
        msg_id = next(self._ids)
        msg: dict[str, Any] = {"id": msg_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = self._session
        self._ws.send(json.dumps(msg))
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            reply = json.loads(self._ws.recv())
            if reply.get("id") == msg_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                result: dict[str, Any] = reply.get("result", {})
                return result
            if "method" in reply:
                self._events.append(reply)
        raise TimeoutError(method)

    def _wait_for(self, method: str) -> None:
        deadline = time.monotonic() + self.timeout_s
        while not any(e["method"] == method for e in self._events):
            if time.monotonic() > deadline:
                raise TimeoutError(method)
            reply = json.loads(self._ws.recv())
            if "method" in reply:
                self._events.append(reply)

    def open(self, path: Path, expression: str, *, screenshot: Path | None = None,
             max_height: int | None = None) -> Page:  # fmt: skip
        """Load ``path`` (a file), evaluate ``expression`` once it has loaded, and collect
        what went wrong; with ``screenshot``, write a PNG of the page (its top
        ``max_height`` pixels, or all of it)."""
        self._events = []
        self._call("Page.navigate", {"url": path.resolve().as_uri()}, session=True)
        self._wait_for("Page.loadEventFired")
        res = self._call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                              "awaitPromise": True}, session=True)  # fmt: skip
        if "exceptionDetails" in res:
            raise RuntimeError(f"evaluating {expression!r}: {res['exceptionDetails']}")
        if screenshot is not None:
            size = self._call("Page.getLayoutMetrics", session=True)["cssContentSize"]
            shot = self._call("Page.captureScreenshot", {
                "format": "png", "captureBeyondViewport": True,
                "clip": {"x": 0, "y": 0, "width": self.width,
                         "height": min(int(size["height"]), max_height or 1 << 30),
                         "scale": 1},
            }, session=True)  # fmt: skip
            screenshot.write_bytes(base64.b64decode(shot["data"]))
        page = Page(res["result"].get("value"))
        for e in self._events:
            p = e.get("params", {})
            if e["method"] == "Runtime.exceptionThrown":
                d = p["exceptionDetails"]
                page.problems.append(f"exception: {d.get('text')} "
                                     f"{d.get('exception', {}).get('description', '')}")
            elif e["method"] == "Runtime.consoleAPICalled" and p["type"] in (
                "error", "warning", "assert"
            ):
                args = " ".join(str(a.get("value", a.get("description"))) for a in p["args"])
                page.problems.append(f"console.{p['type']}: {args}")
            elif e["method"] == "Log.entryAdded" and p["entry"]["level"] in ("error", "warning"):
                page.problems.append(f"log {p['entry']['level']}: {p['entry']['text']}")
            elif e["method"] == "Network.loadingFailed":
                page.problems.append(f"failed load: {p.get('errorText')}")
            elif e["method"] == "Network.requestWillBeSent":
                page.requests.append(p["request"]["url"])
        return page
