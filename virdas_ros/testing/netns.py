"""Two "hosts" on one machine for tests: network namespaces joined by a veth pair (needs root and iproute2).

``two_hosts()`` creates namespaces A and B with unique names per run (so parallel CI jobs never
clash), a veth pair between them with the namespace-internal addresses 10.200.0.1/24 (A) and
10.200.0.2/24 (B), loopback up, and a multicast route (224.0.0.0/4) on the veth so that DDS
discovery (SPDP multicast, ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET) finds the other side. Nothing
outside the two namespaces is touched, and everything is removed on exit (deleting a namespace
deletes its end of the veth, and with it the pair).

``unavailable_reason()`` says why namespaces cannot be used here (``ip`` missing, not root,
``ip netns add`` refused, e.g. in an unprivileged container), for ``pytest.skip``.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

ADDRESS_A = "10.200.0.1"
ADDRESS_B = "10.200.0.2"
PREFIX_LENGTH = 24
MULTICAST_ROUTE = "224.0.0.0/4"
# Fast DDS would use shared memory between processes of one machine, also across network
# namespaces (they share /dev/shm): UDP only, so that the veth is the one path between A and B.
UDP_ONLY_ENV = {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}


class NetnsError(RuntimeError):
    """An ``ip`` command failed while building or changing the namespaces (message: command and stderr)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if check and result.returncode != 0:
        raise NetnsError(f"`ip {' '.join(args)}` failed ({result.returncode}): {result.stderr.strip()}")
    return result


def unavailable_reason() -> str | None:
    """None if two namespaces can be made here; otherwise one line saying why not."""
    if shutil.which("ip") is None:
        return "iproute2 missing: no `ip` command (apt-get install iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root (`ip netns add` as uid 0)"
    probe = f"vdprobe{os.getpid():x}{secrets.token_hex(2)}"
    result = _ip("netns", "add", probe, check=False)
    if result.returncode != 0:
        return f"network namespaces are forbidden here: `ip netns add` failed: {result.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


@dataclass(frozen=True)
class TwoHosts:
    """Namespaces ``a`` and ``b`` (names), their veth ends and addresses; see :func:`two_hosts`."""

    a: str
    b: str
    veth_a: str
    veth_b: str
    address_a: str = ADDRESS_A
    address_b: str = ADDRESS_B

    def command(self, namespace: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``namespace`` (``ip netns exec``; the environment is passed through)."""
        return ["ip", "netns", "exec", namespace, *argv]

    def set_link(self, up: bool) -> None:
        """Cut (``up=False``) or restore the link: A's end of the veth goes down or up, routes restored."""
        state = "up" if up else "down"
        _ip("-n", self.a, "link", "set", self.veth_a, state)
        if up:
            for namespace, device in ((self.a, self.veth_a), (self.b, self.veth_b)):
                _ip("-n", namespace, "route", "replace", MULTICAST_ROUTE, "dev", device)

    def link_is_up(self) -> bool:
        return "state UP" in _ip("-n", self.a, "link", "show", self.veth_a).stdout


@contextlib.contextmanager
def two_hosts() -> Iterator[TwoHosts]:
    """Create the two namespaces and the veth pair; remove everything on exit (also after an error)."""
    token = f"{os.getpid() % 0xFFFF:04x}{secrets.token_hex(2)}"  # unique per run; interface names <= 15 chars
    hosts = TwoHosts(a=f"vd{token}A", b=f"vd{token}B", veth_a=f"vd{token}a", veth_b=f"vd{token}b")
    created: list[str] = []
    try:
        for namespace in (hosts.a, hosts.b):
            _ip("netns", "add", namespace)
            created.append(namespace)
        _ip("link", "add", hosts.veth_a, "netns", hosts.a, "type", "veth", "peer", "name", hosts.veth_b,
            "netns", hosts.b)
        for namespace, device, address in ((hosts.a, hosts.veth_a, hosts.address_a),
                                           (hosts.b, hosts.veth_b, hosts.address_b)):
            _ip("-n", namespace, "addr", "add", f"{address}/{PREFIX_LENGTH}", "dev", device)
            _ip("-n", namespace, "link", "set", "lo", "up")
            _ip("-n", namespace, "link", "set", device, "up")
            _ip("-n", namespace, "route", "add", MULTICAST_ROUTE, "dev", device)
        yield hosts
    finally:
        for namespace in reversed(created):
            _ip("netns", "del", namespace, check=False)


def wait_for(condition: Callable[[], bool], timeout_s: float, poll_s: float = 0.05) -> bool:
    """Poll until ``condition()`` holds or the deadline passes (the subprocesses do the work)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return bool(condition())
        time.sleep(poll_s)
    return True


class Processes:
    """Subprocesses started in namespaces; stopped with SIGINT (then SIGKILL) before the namespaces go."""

    def __init__(self, environment: dict[str, str]) -> None:
        self.environment = environment
        self.running: list[subprocess.Popen] = []

    def start(self, command: list[str], **kwargs) -> subprocess.Popen:
        process = subprocess.Popen(command, env=self.environment, stdin=subprocess.DEVNULL, text=True,
                                   start_new_session=True, **kwargs)
        self.running.append(process)
        return process

    def stop(self, process: subprocess.Popen, timeout_s: float = 10.0) -> int:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGINT)
            try:
                process.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait(timeout=5)
        return process.returncode

    def stop_all(self) -> None:
        for process in reversed(self.running):
            self.stop(process)
