"""Drive Debian's headless Chromium over its DevTools pipe (``--remote-debugging-pipe``):
open pages of the built site, run JavaScript in them and take screenshots, with no
package beyond the standard library.

The DevTools protocol over a pipe is JSON messages separated by NUL bytes; Chromium
reads commands on file descriptor 3 and writes replies and events on descriptor 4.

The browser runs with the network blocked (every host name but the loopback's resolves to
nothing) and logs every request a page makes, the ones its scripts insert included
(``Network.requestWillBeSent``): :attr:`Chromium.requests`, and
:func:`external_requests` picks the ones that would leave the machine.
"""
from __future__ import annotations

import base64
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from urllib.parse import urlsplit

#: The flags of /work/shared/notes/toolchain-notes.md: offline, no first-run work.
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-dev-shm-usage", "--hide-scrollbars", "--remote-debugging-pipe")
#: The network blocked: no host name resolves except the loopback's, and every request
#: that is not for the loopback goes to a proxy on a closed local port (so an address
#: typed as digits fails too); :func:`external_requests` finds them in the request log.
OFFLINE_FLAGS = ("--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE localhost , "
                 "EXCLUDE 127.0.0.1", "--proxy-server=http://127.0.0.1:9")
#: Schemes that never leave the machine.
LOCAL_SCHEMES = ("file", "data", "blob", "about", "chrome", "chrome-extension", "devtools")
LOOPBACK = ("localhost", "127.0.0.1", "::1", "[::1]")


def external_requests(urls) -> list[str]:
    """The URLs among ``urls`` that would leave the machine (not a local scheme, not the
    loopback)."""
    out = []
    for url in urls:
        parts = urlsplit(url)
        if parts.scheme in LOCAL_SCHEMES or (parts.hostname or "") in LOOPBACK:
            continue
        out.append(url)
    return out


class ChromiumError(RuntimeError):
    """Chromium answered a command with an error, or exited."""


class Chromium:
    """One headless Chromium with one tab; use as a context manager.

    Parameters
    ----------
    executable : str
        The browser, e.g. ``/usr/bin/chromium``.
    width, height : int
        Window size [CSS px].
    """

    def __init__(self, executable: str = "chromium", width: int = 1280, height: int = 900):
        self._profile = tempfile.mkdtemp(prefix="pfpa-chromium-")
        # a file, not a pipe: Chromium's chatter must not fill a pipe nobody reads
        self._log = open(Path(self._profile) / "stderr.log", "w+b")
        cmd_r, self._cmd_w = os.pipe()
        self._out_r, out_w = os.pipe()

        def to_fds_3_and_4():   # runs in the child: the pipe ends Chromium expects
            cmd, out = os.dup(cmd_r), os.dup(out_w)   # (either may already be 3 or 4)
            os.dup2(cmd, 3)
            os.dup2(out, 4)

        self._proc = subprocess.Popen(
            [shutil.which(executable) or executable, *FLAGS, *OFFLINE_FLAGS,
             f"--user-data-dir={self._profile}",
             f"--window-size={width},{height}", "about:blank"],
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=self._log,
            pass_fds=(3, 4), preexec_fn=to_fds_3_and_4)
        os.close(cmd_r)
        os.close(out_w)
        self._buf = b""
        self._next_id = 0
        self._events: list[dict] = []
        #: Every URL a page of this tab asked for, in order (since the last :meth:`open`).
        self.requests: list[str] = []
        target = self._call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self._session = self._call("Target.attachToTarget",
                                   {"targetId": target, "flatten": True})["sessionId"]
        self.call("Page.enable")
        self.call("Runtime.enable")
        self.call("Network.enable")
        self.call("Emulation.setDeviceMetricsOverride",
                  {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False})

    # -- the pipe ----------------------------------------------------------------------
    def _read_message(self) -> dict:
        while b"\0" not in self._buf:
            chunk = os.read(self._out_r, 1 << 16)
            if not chunk:
                self._log.seek(0)
                err = self._log.read().decode(errors="replace")
                raise ChromiumError(f"chromium closed its DevTools pipe: {err[-2000:]}")
            self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        msg = json.loads(raw)
        if msg.get("method") == "Network.requestWillBeSent":
            self.requests.append(msg["params"]["request"]["url"])
        elif msg.get("method") == "Network.webSocketCreated":
            self.requests.append(msg["params"]["url"])
        return msg

    def _call(self, method: str, params: dict | None = None, session: str | None = None) -> dict:
        self._next_id += 1
        msg = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            reply = self._read_message()
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise ChromiumError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            if "method" in reply:
                self._events.append(reply)

    def call(self, method: str, params: dict | None = None) -> dict:
        """Send one DevTools command to the tab and return its result."""
        return self._call(method, params, self._session)

    def _wait_event(self, method: str) -> dict:
        while True:
            for i, ev in enumerate(self._events):
                if ev["method"] == method:
                    return self._events.pop(i)
            self._events.append(self._read_message())

    # -- what the tests use ------------------------------------------------------------
    def open(self, url: str) -> None:
        """Load ``url`` and wait for its load event (scripts, images and styles done)."""
        self._events.clear()
        self.requests = []
        result = self.call("Page.navigate", {"url": url})
        if result.get("errorText"):
            raise ChromiumError(f"{url}: {result['errorText']}")
        self._wait_event("Page.loadEventFired")

    def evaluate(self, expression: str):
        """Run JavaScript in the page (promises awaited) and return its JSON value."""
        result = self.call("Runtime.evaluate", {"expression": expression, "awaitPromise": True,
                                                "returnByValue": True})
        if "exceptionDetails" in result:
            raise ChromiumError(f"script failed: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, condition: str, timeout_s: float = 10.0) -> bool:
        """Poll the JavaScript expression ``condition`` in the page every 100 ms until it
        is true or ``timeout_s`` has passed; return its last value (as a bool)."""
        return bool(self.evaluate(
            "new Promise(done => { const t0 = Date.now(); (function poll() {"
            f" const ok = Boolean({condition});"
            f" if (ok || Date.now() - t0 > {1000 * timeout_s}) done(ok);"
            " else setTimeout(poll, 100); })(); })"))

    def screenshot(self, path: Path, full_page: bool = False) -> Path:
        """Save a PNG of the viewport (or of the whole page)."""
        params = {"format": "png"}
        if full_page:
            size = self.call("Page.getLayoutMetrics")["cssContentSize"]
            params.update(captureBeyondViewport=True,
                          clip={"x": 0, "y": 0, "width": size["width"],
                                "height": min(size["height"], 16000), "scale": 1})
        data = self.call("Page.captureScreenshot", params)["data"]
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        try:
            self._call("Browser.close")
        except (ChromiumError, OSError):
            pass
        for fd in (self._cmd_w, self._out_r):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            self._proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        self._log.close()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> "Chromium":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
