"""A headless Chromium driven over the Chrome DevTools protocol (a small CDP client on websockets),
for tests that open the web view."""

from __future__ import annotations

import base64
import itertools
import json
import queue
import shutil
import subprocess
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

# Flags that work on a container without a display, GPU or outside network. WebGL is drawn in
# software (SwiftShader): without a GPU Chromium offers no WebGL at all unless told it may.
CHROMIUM_FLAGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
    "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars", "--mute-audio",
)
CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "chrome")


def find_chromium() -> str | None:
    """The path of a Chromium executable on PATH, or None."""
    for name in CANDIDATES:
        path = shutil.which(name)
        if path:
            return path
    return None


class CdpError(RuntimeError):
    """A DevTools command failed or the browser did not answer in time."""


class HeadlessChromium:
    """One headless Chromium with a fresh profile, opened on ``url``; a context manager.

    :meth:`call` sends a DevTools command to the page and waits for its answer; events the page
    sends meanwhile (``Network.webSocketFrameReceived``, ...) are kept in :attr:`events`.
    """

    def __init__(self, url: str, *, width: int = 1280, height: int = 800, executable: str | None = None,
                 start_timeout_s: float = 60.0) -> None:
        self.url = url
        found = executable or find_chromium()
        if found is None:
            raise CdpError("no Chromium on PATH (Debian: apt-get install chromium)")
        self.executable: str = found
        self.width, self.height = width, height
        self.start_timeout_s = start_timeout_s
        self.events: list[dict] = []
        self._ids = itertools.count(1)
        self._answers: dict[int, queue.Queue] = {}
        self._lock = threading.Lock()

    def __enter__(self) -> HeadlessChromium:
        from websockets.sync.client import connect

        self._profile = tempfile.mkdtemp(prefix="virdas-chromium-")
        self.process = subprocess.Popen(
            [self.executable, *CHROMIUM_FLAGS, f"--user-data-dir={self._profile}", "--remote-debugging-port=0",
             f"--window-size={self.width},{self.height}", self.url],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            port = self._devtools_port()
            page = self._page_target(port)
            self._socket = connect(page["webSocketDebuggerUrl"], max_size=64 * 1024 * 1024, open_timeout=30)
        except BaseException:
            self._stop_process()
            raise
        self._reader = threading.Thread(target=self._read, name="cdp-reader", daemon=True)
        self._reader.start()
        # The window size includes a headless window's frame; the page's viewport is set exactly.
        self.call("Emulation.setDeviceMetricsOverride", width=self.width, height=self.height,
                  deviceScaleFactor=1, mobile=False)
        return self

    def _devtools_port(self) -> int:
        active = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                stderr = self.process.stderr.read() if self.process.stderr is not None else b""  # piped
                raise CdpError(f"chromium exited with {self.process.returncode}: "
                               f"{stderr.decode(errors='replace')[-2000:]}")
            if active.is_file():
                lines = active.read_text().split()
                if lines:
                    return int(lines[0])
            time.sleep(0.05)  # polling a file the browser writes once; no event to wait on
        raise CdpError(f"chromium wrote no DevToolsActivePort within {self.start_timeout_s} s")

    def _page_target(self, port: int) -> dict:
        deadline = time.monotonic() + self.start_timeout_s
        while time.monotonic() < deadline:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as response:
                targets = json.load(response)
            pages = [t for t in targets if t.get("type") == "page"]
            if pages:
                return pages[0]
            time.sleep(0.05)
        raise CdpError("chromium opened no page")

    def _read(self) -> None:
        try:
            for raw in self._socket:
                message = json.loads(raw)
                if "id" in message:
                    with self._lock:
                        answer = self._answers.get(message["id"])
                    if answer is not None:
                        answer.put(message)
                else:
                    self.events.append(message)
        except Exception:  # the socket closed: the browser is going away
            pass

    def call(self, method: str, timeout_s: float = 30.0, **params) -> dict:
        call_id = next(self._ids)
        answer: queue.Queue = queue.Queue()
        with self._lock:
            self._answers[call_id] = answer
        self._socket.send(json.dumps({"id": call_id, "method": method, "params": params}))
        try:
            message = answer.get(timeout=timeout_s)
        except queue.Empty:
            raise CdpError(f"{method}: no answer within {timeout_s} s") from None
        finally:
            with self._lock:
                self._answers.pop(call_id, None)
        if "error" in message:
            raise CdpError(f"{method}: {message['error']}")
        return message.get("result", {})

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (JSON-serialisable values)."""
        result = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise CdpError(f"page raised: {result['exceptionDetails']}")
        return result["result"].get("value")

    def screenshot_png(self) -> bytes:
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    def websocket_frames(self) -> list[bytes]:
        """The binary websocket frames the page has received since ``Network.enable`` (decoded)."""
        frames = []
        for event in list(self.events):
            if event.get("method") == "Network.webSocketFrameReceived":
                response = event["params"]["response"]
                if response.get("opcode") == 2:
                    frames.append(base64.b64decode(response["payloadData"]))
        return frames

    def _stop_process(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(timeout=10)
        shutil.rmtree(self._profile, ignore_errors=True)

    def __exit__(self, *exc_info) -> None:
        try:
            self._socket.close()
        finally:
            self._stop_process()
