"""Fixtures of the web view tests: a free TCP port, and Chromium or a skip that says why."""

from __future__ import annotations

import socket

import pytest


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nothing listens on now (the view takes the next one if it is taken meanwhile)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture
def port() -> int:
    return free_port()


@pytest.fixture
def chromium() -> str:
    from virdas_ros.testing.browser import find_chromium

    path = find_chromium()
    if path is None:
        pytest.skip("no Chromium on PATH: tools/setup.sh installs Debian's chromium when run as root; "
                    "elsewhere run `apt-get install chromium`")
    return path
