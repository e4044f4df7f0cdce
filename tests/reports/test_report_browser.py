"""The HTML report in a real headless Chromium: it renders, logs no error, and fetches nothing.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: file
descriptors 3 and 4, one JSON message per NUL-terminated frame), so no extra Python package
is needed. CI installs the browser with ``apt-get install -y chromium``; without it these
tests are skipped, saying so.
"""

from __future__ import annotations

import base64
import io
import json
import os
import select
import shutil
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = next(
    (p for p in map(shutil.which, ("chromium", "chromium-browser", "google-chrome")) if p), None
)
EXAMPLE = Path(__file__).resolve().parents[2] / "reports" / "example" / "index.html"

needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason="Chromium is not installed (Debian/Ubuntu: apt-get install -y chromium)",
)


class Browser:
    """A headless Chromium with one page, spoken to over the DevTools pipe."""

    def __init__(self, profile: Path) -> None:
        to_chrome_r, self._send = os.pipe()
        self._recv, from_chrome_w = os.pipe()

        def fds():  # the child's fd 3 reads our commands, fd 4 carries its answers
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        args = [
            CHROMIUM,
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--remote-debugging-pipe",
            f"--user-data-dir={profile}",
            "--no-first-run",
            "--no-default-browser-check",
            "--disable-extensions",
            "--disable-background-networking",
            "--hide-scrollbars",
            "--host-resolver-rules=MAP * ~NOTFOUND",
            "about:blank",
        ]
        self.proc = subprocess.Popen(
            args,
            pass_fds=(3, 4),
            preexec_fn=fds,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buf, self._id, self.events = b"", 0, []
        target = self.call("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)[
            "sessionId"
        ]
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable", session=True)

    def call(self, method: str, session: bool = False, timeout: float = 30.0, **params):
        self._id += 1
        msg = {"id": self._id, "method": method, "params": params}
        if session:
            msg["sessionId"] = self.session
        os.write(self._send, json.dumps(msg).encode() + b"\0")
        reply = self._wait(lambda m: m.get("id") == self._id, timeout)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def _wait(self, match, timeout: float) -> dict:
        end = time.monotonic() + timeout
        while True:
            while b"\0" in self._buf:
                frame, self._buf = self._buf.split(b"\0", 1)
                msg = json.loads(frame)
                if match(msg):
                    return msg
                self.events.append(msg)
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError("Chromium did not answer")
            ready, _, _ = select.select([self._recv], [], [], left)
            if ready:
                chunk = os.read(self._recv, 1 << 20)
                if not chunk:
                    raise RuntimeError("Chromium closed the pipe")
                self._buf += chunk

    def load(self, url: str) -> None:
        self.call("Page.navigate", session=True, url=url)
        seen = any(e.get("method") == "Page.loadEventFired" for e in self.events)
        if not seen:
            self._wait(lambda m: m.get("method") == "Page.loadEventFired", 30.0)
        time.sleep(0.3)  # let late console messages arrive
        self.call("Runtime.evaluate", session=True, expression="1")

    def evaluate(self, expression: str):
        return self.call(
            "Runtime.evaluate", session=True, expression=expression, returnByValue=True
        )["result"]["value"]

    def screenshot(self, width: int, height: int) -> bytes:
        self.call(
            "Emulation.setDeviceMetricsOverride",
            session=True,
            width=width,
            height=height,
            deviceScaleFactor=1,
            mobile=False,
        )
        data = self.call("Page.captureScreenshot", session=True, format="png")["data"]
        return base64.b64decode(data)

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5)
        except (RuntimeError, TimeoutError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._send)
        os.close(self._recv)


@pytest.fixture
def browser(tmp_path):
    b = Browser(tmp_path / "profile")
    yield b
    b.close()


def console_errors(events) -> list[str]:
    out = []
    for e in events:
        method, p = e.get("method"), e.get("params", {})
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert", "warning"):
            out.append(f"console.{p['type']}: {p.get('args')}")
        elif method == "Runtime.exceptionThrown":
            out.append(f"exception: {p.get('exceptionDetails', {}).get('text')}")
        elif method == "Log.entryAdded" and p.get("entry", {}).get("level") in ("error", "warning"):
            out.append(f"log: {p['entry'].get('text')}")
    return out


def requests(events) -> list[str]:
    return [
        e["params"]["request"]["url"]
        for e in events
        if e.get("method") == "Network.requestWillBeSent"
    ]


def check_page(browser: Browser, page: Path) -> bytes:
    url = page.resolve().as_uri()
    browser.load(url)
    assert console_errors(browser.events) == []
    assert [r for r in requests(browser.events) if r != url and not r.startswith("data:")] == []
    assert browser.evaluate("document.querySelectorAll('section').length") == 7
    plots = browser.evaluate(
        "Array.from(document.querySelectorAll('.plot svg'))"
        ".map(s => s.getBoundingClientRect().width)"
    )
    assert plots and min(plots) > 200  # every inline figure laid out at a real size
    height = int(browser.evaluate("document.documentElement.scrollHeight"))
    return browser.screenshot(1100, min(height, 12000))


def assert_not_blank(png: bytes) -> None:
    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    pixels = np.asarray(image).reshape(-1, 3)
    non_white = float(np.mean(pixels.min(axis=1) < 235))
    assert non_white > 0.03, f"screenshot looks blank ({non_white:.1%} non-white pixels)"
    assert len(np.unique(pixels[::7], axis=0)) > 50  # figures in colour, not a flat page


@needs_chromium
def test_generated_report_renders_offline_without_errors(browser, full_report, tmp_path):
    png = check_page(browser, full_report / "index.html")
    assert_not_blank(png)
    (tmp_path / "shot.png").write_bytes(png)


@needs_chromium
@pytest.mark.skipif(not EXAMPLE.is_file(), reason="the committed example report is missing")
def test_committed_example_report_renders(browser):
    assert_not_blank(check_page(browser, EXAMPLE))


@needs_chromium
def test_the_check_notices_a_page_that_fetches(browser, tmp_path):
    page = tmp_path / "bad.html"
    page.write_text(
        '<!doctype html><section></section><img src="https://example.invalid/x.png">'
        "<script>console.error('boom')</script>",
        encoding="utf-8",
    )
    with pytest.raises(AssertionError):
        check_page(browser, page)
    assert "https://example.invalid/x.png" in requests(browser.events)
    assert any("boom" in e for e in console_errors(browser.events))
