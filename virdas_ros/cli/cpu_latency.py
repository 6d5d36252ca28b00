"""Hold a CPU wake-up latency request (PM QoS) until Ctrl-C: idle CPUs poll, messages wake nodes sooner."""

from __future__ import annotations

import argparse
import signal
import sys
import threading


def add_latency_argument(parser: argparse.ArgumentParser) -> None:
    """``--cpu-latency-us``: ``virdas run`` holds the request while its graph runs."""
    parser.add_argument("--cpu-latency-us", type=int, metavar="US",
                        help="hold a CPU wake-up latency request of US microseconds while the graph runs (PM QoS, "
                        "/dev/cpu_dma_latency; 0: idle CPUs poll; needs root; `virdas cpu-latency --help`)")


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser(
        "cpu-latency", help=__doc__.splitlines()[0],
        description="Ask the kernel to keep every CPU's wake-up latency at most --us microseconds until Ctrl-C "
        "(SIGINT or SIGTERM), by holding /dev/cpu_dma_latency open, as cyclictest does. For a graph of one "
        "process per node on a machine whose idle CPUs halt at once (virtual machines): each message then wakes "
        "its node without waiting for the hypervisor. A polling CPU is busy to the hypervisor and the power "
        "budget. Needs root (or write access to the device). Prints the request in effect and exits 1 if it "
        "cannot be held.")
    parser.add_argument("--us", type=int, default=0, help="the wake-up latency to hold [us] (default 0: idle CPUs poll)")
    parser.set_defaults(func=run)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def run(args: argparse.Namespace) -> int:
    from virdas_ros.session.cpu_latency import cpu_wakeup_latency_held, current_request_us

    stopped = threading.Event()
    # Handlers that only set the flag: no KeyboardInterrupt, no death by SIGTERM with the request open.
    previous = {signum: signal.signal(signum, lambda signum, frame: stopped.set()) for signum in STOP_SIGNALS}
    try:
        with cpu_wakeup_latency_held(args.us) as request:
            print(request.text(), flush=True)
            if not request.held:
                return 1
            print(f"in effect: {current_request_us()} us; Ctrl-C ends the request", flush=True)
            while not stopped.wait(0.5):  # the handlers run between waits
                pass
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    print("request ended", flush=True)
    return 0
