"""The generated reports in a real browser: headless Chromium over the DevTools protocol.

A tiny patch suite is run, ``reports/index.html`` is built over the store
(:func:`harness.report.index.build_index`) and served from 127.0.0.1 by
``http.server`` (so that a missing file is a 404 and not a browser error
page).  Chromium (Debian's ``/usr/bin/chromium``, installed by ``.ci/run``)
is driven through ``--remote-debugging-pipe``: DevTools messages on file
descriptors 3 and 4, no websocket, no driver download, no extra package.
On every page reachable from the index: every ``<img>`` has loaded (a
decoded image with a width), every link resolves (same-site files answer
200, ``#anchors`` name an element of their page) and nothing is fetched
from another origin (the report must open offline).  A full-page screenshot
of the index is saved and checked to be a non-blank PNG.
"""
from __future__ import annotations

import base64
import functools
import http.server
import json
import os
import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path
from urllib.parse import urldefrag, urlparse

import pytest

from harness.runner import Store, run_suite
from harness.suite import load_suite
from conftest import tiny_suite

CHROMIUM = os.environ.get("HARNESS_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not Path(CHROMIUM).is_file(),
                       reason=f"Chromium not found ({CHROMIUM}); install it with "
                              "'apt-get install -y chromium' (.ci/run does)"),
]

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio"]

SUITE = tiny_suite("browser_tiny", "Tiny patch suite for the browser test.")

# Runs in the page; resolves to {images, links, external} once every image settled.
CHECK_JS = r"""
(async () => {
  const imgs = [...document.images];
  await Promise.all(imgs.map(i => i.complete ? null :
      new Promise(r => { i.addEventListener('load', r); i.addEventListener('error', r); })));
  const here = location.origin + location.pathname;
  const images = imgs.map(i => ({src: i.getAttribute('src'),
                                 ok: i.complete && i.naturalWidth > 0 && i.naturalHeight > 0}));
  const links = [];
  for (const a of document.querySelectorAll('a[href]')) {
    const href = a.getAttribute('href');
    const url = new URL(href, document.baseURI);
    let ok = false, why = '';
    if (url.origin !== location.origin) { why = 'external link'; }
    else if (url.origin + url.pathname === here) {
      ok = !url.hash || !!document.getElementById(decodeURIComponent(url.hash.slice(1)));
      why = ok ? '' : 'no element with this id';
    } else {
      try { const r = await fetch(url.href, {cache: 'no-store'}); ok = r.ok; why = 'HTTP ' + r.status; }
      catch (e) { why = String(e); }
    }
    links.push({href, url: url.href, ok, why});
  }
  const external = performance.getEntriesByType('resource').map(e => e.name)
      .filter(n => new URL(n).origin !== location.origin);
  return {images, links, external, title: document.title};
})()
"""


def _high_fd(fd: int) -> int:
    """A duplicate of ``fd`` numbered 10 or more; ``fd`` is closed."""
    import fcntl

    high = fcntl.fcntl(fd, fcntl.F_DUPFD, 10)
    os.close(fd)
    return high


class Chromium:
    """Chromium with the DevTools protocol on a pipe (``--remote-debugging-pipe``)."""

    def __init__(self, profile: Path, timeout: float = 60.0):
        to_child_r, self._w = os.pipe()
        self._r, from_child_w = os.pipe()
        # Chromium reads commands on fd 3 and writes replies on fd 4; the child's
        # ends are first moved above 9 so that they cannot collide with 3 and 4
        to_child_r, from_child_w = (_high_fd(to_child_r), _high_fd(from_child_w))
        cmd = ('exec "$0" "$@" 3<&%d 4>&%d %d<&- %d>&-'
               % (to_child_r, from_child_w, to_child_r, from_child_w))
        self.proc = subprocess.Popen(
            ["bash", "-c", cmd, CHROMIUM, *FLAGS, f"--user-data-dir={profile}",
             "--remote-debugging-pipe", "about:blank"],
            pass_fds=(to_child_r, from_child_w), stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_child_r)
        os.close(from_child_w)
        self.timeout = timeout
        self._next = 0
        self._messages: queue.Queue = queue.Queue()
        self._events: list = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        buf = b""
        while True:
            try:
                chunk = os.read(self._r, 1 << 16)
            except OSError:
                chunk = b""
            if not chunk:
                self._messages.put(None)
                return
            buf += chunk
            while b"\0" in buf:
                msg, buf = buf.split(b"\0", 1)
                self._messages.put(json.loads(msg))

    def _pump(self, deadline):
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError("Chromium did not answer in time")
        try:
            msg = self._messages.get(timeout=left)
        except queue.Empty:
            raise TimeoutError("Chromium did not answer in time") from None
        if msg is None:
            raise RuntimeError(f"Chromium exited (status {self.proc.poll()})")
        return msg

    def send(self, method, params=None, session=None):
        self._next += 1
        mid = self._next
        msg = {"id": mid, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        while True:
            reply = self._pump(deadline)
            if reply.get("id") == mid:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if "method" in reply:
                self._events.append(reply)

    def wait_event(self, method, session=None):
        deadline = time.monotonic() + self.timeout
        while True:
            for i, ev in enumerate(self._events):
                if ev["method"] == method and (session is None or ev.get("sessionId") == session):
                    return self._events.pop(i)
            msg = self._pump(deadline)
            if "method" in msg:
                self._events.append(msg)

    def open(self, url, width=1280, height=900):
        """Open ``url`` in a new tab, wait for its load event; return the session id."""
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget",
                            {"targetId": target, "flatten": True})["sessionId"]
        self.send("Page.enable", session=session)
        self.send("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
                  session=session)
        self._events.clear()
        nav = self.send("Page.navigate", {"url": url}, session=session)
        if nav.get("errorText"):
            raise RuntimeError(f"{url}: {nav['errorText']}")
        self.wait_event("Page.loadEventFired", session)
        return session

    def evaluate(self, session, expression):
        res = self.send("Runtime.evaluate", {"expression": expression, "awaitPromise": True,
                                             "returnByValue": True}, session=session)
        if "exceptionDetails" in res:
            raise RuntimeError(f"page script failed: {res['exceptionDetails']}")
        return res["result"]["value"]

    def screenshot(self, session) -> bytes:
        data = self.send("Page.captureScreenshot",
                         {"format": "png", "captureBeyondViewport": True}, session=session)
        return base64.b64decode(data["data"])

    def close(self):
        try:
            self.send("Browser.close")
        except Exception:
            pass
        try:
            self.proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self._w, self._r):
            try:
                os.close(fd)
            except OSError:
                pass


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    """A built report tree served on 127.0.0.1: (base URL, reports dir)."""
    from harness.report.index import build_index

    tmp = tmp_path_factory.mktemp("browser")
    suites = tmp / "suites"
    suites.mkdir()
    (suites / "browser_tiny.toml").write_text(SUITE)
    store = Store(tmp / "results")
    run_suite(load_suite(suites / "browser_tiny.toml"), store, progress=False)
    reports = tmp / "reports"
    result = build_index(store.root, reports, suites)
    assert result.path == reports / "index.html" and not result.problems
    handler = functools.partial(_Quiet, directory=str(reports))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/", reports
    finally:
        server.shutdown()
        server.server_close()


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    b = Chromium(tmp_path_factory.mktemp("chromium-profile"))
    try:
        yield b
    finally:
        b.close()


def _same_site_pages(base, result):
    """The HTML pages linked from a page, on our server."""
    out = []
    for link in result["links"]:
        url, _ = urldefrag(link["url"])
        if url.startswith(base) and urlparse(url).path.endswith((".html", "/")):
            out.append(url)
    return out


def test_every_image_loads_and_no_link_is_broken(site, browser):
    base, reports = site
    todo, seen, checked = [base + "index.html"], set(), {}
    while todo:
        url = todo.pop(0)
        if url in seen:
            continue
        seen.add(url)
        session = browser.open(url)
        result = browser.evaluate(session, CHECK_JS)
        checked[url] = result
        todo += _same_site_pages(base, result)
    # the index and the suite's page were both visited
    assert base + "index.html" in checked and base + "browser_tiny/index.html" in checked
    for url, res in checked.items():
        bad_img = [i["src"] for i in res["images"] if not i["ok"]]
        bad_link = [(lnk["href"], lnk["why"]) for lnk in res["links"] if not lnk["ok"]]
        assert not bad_img, f"{url}: images not loaded: {bad_img}"
        assert not bad_link, f"{url}: broken links: {bad_link}"
        assert not res["external"], f"{url}: fetched from another origin: {res['external']}"
    index = checked[base + "index.html"]
    # the index shows the suite's figures (thumbnails) and links to its page
    assert len(index["images"]) >= 3
    assert any(lnk["href"] == "browser_tiny/index.html" for lnk in index["links"])
    assert len(checked[base + "browser_tiny/index.html"]["images"]) >= 3


def test_screenshot_of_the_index(site, browser, tmp_path):
    import matplotlib.image as mpimg
    import numpy as np

    base, reports = site
    session = browser.open(base + "index.html")
    browser.evaluate(session, CHECK_JS)  # waits until every image has settled
    png = browser.screenshot(session)
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    shot = tmp_path / "index.png"
    shot.write_bytes(png)
    img = mpimg.imread(shot)
    assert img.shape[1] == 1280 and img.shape[0] > 900  # the whole page, taller than a screen
    assert float(np.asarray(img[..., :3]).std()) > 0.02  # not a blank page
