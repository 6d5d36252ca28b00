"""A real browser on the live view: headless Chromium opens the page while the peg recording is replayed
through the composed graph, and the page shows the peg moving, the events arriving and a scene that is drawn.
The view is a process of its own, as `virdas run --view` starts it."""

from __future__ import annotations

import io
import os
import re
import threading
from pathlib import Path

import numpy as np
import pytest

from virdas_ros.session.graph import ComposedGraph, GraphOptions

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"
PEG_ROW = re.compile(r"peg\s+(-?\d+\.\d), (-?\d+\.\d), (-?\d+\.\d)")
# The README's screenshot is this test's, written where this variable points:
#   VIRDAS_VIEW_SCREENSHOT=docs/web-view.png .venv/bin/python -m pytest test/view/test_browser_session.py
SCREENSHOT_ENV = "VIRDAS_VIEW_SCREENSHOT"


class PagePoll:
    """The page's text, read over CDP every ``period_s`` by a thread of its own: the graph spins on,
    never waiting for the browser (on simulated time a graph that waits slows the session down)."""

    def __init__(self, browser, period_s: float = 0.25) -> None:
        self.browser, self.period_s = browser, period_s
        self.text = ""
        self.peg_positions_mm: list[tuple[float, float, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.read_now()

    def read_now(self) -> str:
        text = self.browser.evaluate("document.body ? document.body.innerText : ''") or ""
        match = PEG_ROW.search(text)
        if match:
            position = tuple(float(v) for v in match.groups())
            if not self.peg_positions_mm or self.peg_positions_mm[-1] != position:
                self.peg_positions_mm.append(position)
        self.text = text
        return text

    def read(self) -> str:
        return self.text

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=30)


def dismiss_notifications(browser) -> None:
    """Close the page's toasts (viser warns that WebGL runs in software here) so the screenshot shows the scene."""
    browser.evaluate("""document.querySelectorAll('.mantine-Notification-root button, .mantine-Notification-closeButton')
        .forEach(b => b.click()); true""")


def image_statistics(png: bytes) -> tuple[tuple[int, int], float, int]:
    """(size, standard deviation of the grey levels, number of distinct colours) of a PNG."""
    from PIL import Image

    image = Image.open(io.BytesIO(png)).convert("RGB")
    pixels = np.asarray(image, dtype=float)
    return image.size, float(pixels.mean(axis=2).std()), len(np.unique(pixels.reshape(-1, 3), axis=0))


@pytest.mark.timeout(900)
def test_the_page_shows_the_replayed_peg_session(ros_graph, chromium, port, tmp_path):
    from virdas_ros.testing.browser import HeadlessChromium

    with HeadlessChromium("about:blank", executable=chromium) as browser:
        graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, experience_table=tmp_path / "experience.json",
                                           view={"port": port}), ros_graph.context)
        try:
            player = graph.nodes["bag_player"]
            view = graph.view_process
            assert view is not None and "web_view" not in graph.nodes
            # Hold the recording (and so the simulated time) until the page is up: the test is about
            # what the page shows while the peg moves, and Chromium's first page load takes seconds.
            player.playback_clock.pause()
            browser.call("Page.navigate", url=view.url)
            page = PagePoll(browser)
            # The panels come over the page's websocket: drawn, the page is connected to the view.
            assert graph.spin_until(lambda: "Stiffness" in page.read(), timeout_s=180), page.text
            player.playback_clock.resume()
            assert graph.spin_until(lambda: bool(page.read()) and page.peg_positions_mm, timeout_s=60), page.text
            start_mm = page.peg_positions_mm[0]

            # The peg is carried over the hole and pushed in; the page must show it moving and the joint form.
            moved = graph.spin_until(lambda: bool(page.read()) and len(page.peg_positions_mm) >= 5
                                     and "joint formed" in page.text, timeout_s=300)
            assert moved, (page.peg_positions_mm, page.text)
            assert graph.spin_until(lambda: "joint changed" in page.read() and "(revolute)" in page.text,
                                    timeout_s=120), page.text
            dismiss_notifications(browser)
            graph.spin_for(0.5)  # the page draws the newest state before the screenshot
            png = browser.screenshot_png()  # the peg held in its seat: the hand, the spring, the joint's axis
            graph.run()  # to the end of the recording: the peg released in its seat
            graph.spin_until(lambda: "ungrasped" in page.read(), timeout_s=60)
            page.stop()
            text = page.read_now()
        finally:
            graph.close()

    assert view.frames_pushed is not None, list(view.output.lines)[-20:]  # the view's stop line
    frames_pushed, push_errors = view.frames_pushed
    assert frames_pushed > 0 and push_errors == 0, list(view.output.lines)[-20:]
    assert view.process.returncode == 0
    for kind in ("grasped", "captured", "joint formed", "joint changed", "ungrasped"):
        assert kind in text, (kind, text)
    # The peg went up (carried), over (x 50 mm to 0) and down into the hole (centre at z = 25 mm).
    positions_mm = np.array(page.peg_positions_mm)
    assert positions_mm[:, 2].max() > start_mm[2] + 20.0, positions_mm
    end_mm = positions_mm[-1]
    assert abs(end_mm[0]) < 1.5 and abs(end_mm[1]) < 1.5 and abs(end_mm[2] - 25.0) < 1.5, end_mm
    assert "Cf force stiffness" in text and "beta/alpha translation" in text

    (tmp_path / "view.png").write_bytes(png)
    size, grey_std, colours = image_statistics(png)
    assert size == (1280, 800)
    # A blank page is one colour; the scene has the grid, two shaded meshes and the panel.
    assert grey_std > 10.0 and colours > 500, (grey_std, colours)
    target = os.environ.get(SCREENSHOT_ENV)
    if target:
        Path(target).write_bytes(png)
