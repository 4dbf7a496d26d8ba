"""A Chrome DevTools Protocol client on a pipe, for the browser tests of the report and the
live page (no package beyond the standard library: ``--remote-debugging-pipe``, requests on
fd 3, replies on fd 4, NUL-separated JSON).

:class:`DevTools` starts one headless Chromium with a fresh profile; :meth:`DevTools.page`
opens a tab with a viewport, and :class:`Page` navigates, evaluates JavaScript, takes
screenshots and returns the console errors. Tests skip with the reason when no Chromium is
installed (:func:`chromium` is None; CI: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

#: Reason given by the tests that skip without a browser.
NO_CHROMIUM = "Chromium is not installed (apt-get install -y chromium)"


def chromium() -> str | None:
    """The Chromium executable, or None."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


class DevTools:
    """The smallest Chrome DevTools Protocol client: one browser over a pipe."""

    def __init__(self, exe: str, profile: Path) -> None:
        self._stderr = (profile.parent / "chromium-stderr.txt").open("w+b")
        to_browser_r, to_browser_w = os.pipe()
        from_browser_r, from_browser_w = os.pipe()
        # high, close-on-exec copies, so the child can dup2 them onto fds 3 and 4
        self._child_in = fcntl.fcntl(to_browser_r, fcntl.F_DUPFD_CLOEXEC, 100)
        self._child_out = fcntl.fcntl(from_browser_w, fcntl.F_DUPFD_CLOEXEC, 100)
        os.close(to_browser_r)
        os.close(from_browser_w)
        self._w, self._r = to_browser_w, from_browser_r
        child_in, child_out = self._child_in, self._child_out

        def fds() -> None:
            os.dup2(child_in, 3)
            os.dup2(child_out, 4)

        self.proc = subprocess.Popen(
            [
                exe,
                "--headless",
                "--disable-gpu",
                "--no-sandbox",
                "--disable-quic",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--hide-scrollbars",
                "--remote-debugging-pipe",
                f"--user-data-dir={profile}",
                "about:blank",
            ],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._stderr,
            preexec_fn=fds,
            close_fds=False,
        )
        os.close(self._child_in)
        os.close(self._child_out)
        self._buf = b""
        self._id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict[str, Any] | None = None, session: str = "") -> int:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        return self._id

    def _next(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("no answer from Chromium")
            ready, _, _ = select.select([self._r], [], [], left)
            if ready:
                chunk = os.read(self._r, 1 << 16)
                if not chunk:
                    raise RuntimeError("Chromium closed the DevTools pipe")
                self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        msg: dict[str, Any] = json.loads(raw)
        return msg

    def call(
        self,
        method: str,
        params: dict[str, Any] | None = None,
        session: str = "",
        timeout: float = 15,
    ) -> dict[str, Any]:
        wanted = self.send(method, params, session)
        deadline = time.monotonic() + timeout
        while True:
            msg = self._next(deadline)
            if msg.get("id") == wanted:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                result: dict[str, Any] = msg.get("result", {})
                return result
            self.events.append(msg)

    def wait_event(self, method: str, timeout: float = 15) -> dict[str, Any]:
        for i, ev in enumerate(self.events):
            if ev.get("method") == method:
                return self.events.pop(i)
        deadline = time.monotonic() + timeout
        while True:
            msg = self._next(deadline)
            if msg.get("method") == method:
                return msg
            self.events.append(msg)

    def close(self) -> str:
        try:
            self.send("Browser.close")
            self.proc.wait(timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            self.proc.kill()
            self.proc.wait(timeout=10)
        finally:
            os.close(self._w)
            os.close(self._r)
        self._stderr.seek(0)
        text = self._stderr.read().decode("utf-8", "replace")
        self._stderr.close()
        return text

    def page(self, width: int = 1280, height: int = 800) -> Page:
        """A new tab with a ``width`` x ``height`` CSS-pixel viewport, its Page, Runtime and
        Log domains enabled (console messages, exceptions and log entries are collected)."""
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable", session=session)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
            session=session,
        )
        return Page(self, session)


class Page:
    """One tab of :class:`DevTools`."""

    def __init__(self, cdp: DevTools, session: str) -> None:
        self.cdp = cdp
        self.session = session

    def goto(self, url: str, timeout: float = 30) -> None:
        """Navigate to ``url`` and wait for its load event."""
        self.cdp.events = [e for e in self.cdp.events if e.get("method") != "Page.loadEventFired"]
        self.cdp.call("Page.navigate", {"url": url}, session=self.session)
        self.cdp.wait_event("Page.loadEventFired", timeout=timeout)

    def js(self, expression: str) -> Any:
        """The value of a JavaScript expression (JSON-able), evaluated in the page."""
        got = self.cdp.call(
            "Runtime.evaluate",
            {"expression": expression, "returnByValue": True, "awaitPromise": True},
            session=self.session,
        )
        if "exceptionDetails" in got:
            raise RuntimeError(f"{expression[:60]}...: {got['exceptionDetails']}")
        return got["result"].get("value")

    def screenshot(self, path: Path) -> Path:
        """A PNG of the viewport (the first screen) written to ``path``."""
        got = self.cdp.call("Page.captureScreenshot", {"format": "png"}, session=self.session)
        path.write_bytes(base64.b64decode(got["data"]))
        return path

    def errors(self) -> list[dict[str, Any]]:
        """Console errors and warnings, uncaught exceptions and error log entries so far."""
        self.js("1")  # drain what the browser sent before
        return console_errors(self.cdp.events)


def console_errors(events: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The DevTools ``events`` that are console errors or warnings, uncaught exceptions or
    error log entries."""
    return [
        ev
        for ev in events
        if ev.get("method") == "Runtime.exceptionThrown"
        or (
            ev.get("method") == "Runtime.consoleAPICalled"
            and ev["params"].get("type") in ("error", "assert", "warning")
        )
        or (
            ev.get("method") == "Log.entryAdded"
            and ev["params"]["entry"].get("level") in ("error", "warning")
        )
    ]
