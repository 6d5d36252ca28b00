"""Holding the kernel's CPU wake-up latency request (PM QoS) while a graph runs.

Linux keeps idle CPUs in the deepest idle state whose exit latency fits every open request on
``/dev/cpu_dma_latency`` (a 32-bit value in microseconds; the request lasts while the file is open).
On a virtual machine whose guest halts idle CPUs at once (``cpuidle_haltpoll``, ``haltpoll.guest_halt_poll_ns=0``),
every message that reaches an idle node process waits for the hypervisor to wake a CPU; with a
request of 0 the idle CPUs poll instead and a wake-up costs a few microseconds. Real-time Linux setups
do the same (``cyclictest`` holds 0 by default, ``tuned``'s latency-performance profile holds a small
value). The price: a polling CPU is a busy one to the hypervisor and to the power budget, so this is
an opt-in (``virdas cpu-latency``, ``virdas run --cpu-latency-us``), and it needs write access to the
device (root). docs/benchmarks.md, "Graph latency: what its tail follows", gives the figures.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

CPU_DMA_LATENCY = Path("/dev/cpu_dma_latency")
MAX_REQUEST_US = 2_000_000_000  # the kernel's PM QoS values are signed 32-bit


@dataclass(frozen=True)
class LatencyRequest:
    """What became of a request: ``held`` while the graph runs, else ``reason`` says why not."""

    max_us: int
    held: bool
    reason: str = ""

    def text(self) -> str:
        if self.held:
            return f"CPU wake-up latency held at {self.max_us} us (PM QoS)"
        return f"CPU wake-up latency not held: {self.reason}; the machine's idle policy holds"


def checked_request_us(max_us: int) -> int:
    """``max_us`` if the kernel takes it, else ValueError."""
    if isinstance(max_us, bool) or not isinstance(max_us, int) or not 0 <= max_us <= MAX_REQUEST_US:
        raise ValueError(f"CPU wake-up latency must be an integer from 0 to {MAX_REQUEST_US} us, got {max_us!r}")
    return max_us


@contextmanager
def cpu_wakeup_latency_held(max_us: int, device: Path = CPU_DMA_LATENCY) -> Iterator[LatencyRequest]:
    """Ask the kernel to keep every CPU's wake-up latency at most ``max_us`` [us] inside the ``with``.

    A device that cannot be opened (not Linux, no PM QoS, no permission) does not stop the graph: the
    request comes back not held, with the reason. ValueError for a value out of range."""
    checked_request_us(max_us)
    handle: BinaryIO | None = None
    try:
        handle = open(device, "wb", buffering=0)  # noqa: SIM115 - open while the request holds
        handle.write(struct.pack("=i", max_us))
    except PermissionError:
        reason = f"no permission to write {device} (root, or write access to it, is needed)"
    except FileNotFoundError:
        reason = f"{device} does not exist (no PM QoS on this system)"
    except OSError as error:
        reason = f"{device}: {error.strerror or error}"
    else:
        reason = ""
    if reason and handle is not None:
        handle.close()
        handle = None
    try:
        yield LatencyRequest(max_us, handle is not None, reason)
    finally:
        if handle is not None:
            handle.close()  # the request ends with the file


def current_request_us(device: Path = CPU_DMA_LATENCY) -> int | None:
    """The kernel's effective request [us] (the smallest one open), or None if it cannot be read."""
    try:
        data = device.read_bytes()[:4]
    except OSError:
        return None
    return struct.unpack("=i", data)[0] if len(data) == 4 else None
