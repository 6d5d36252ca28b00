"""run_node's stop: Ctrl-C ends a node as SIGTERM does, and a hung rclpy teardown does not keep the process alive."""

import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

from virdas_ros.ros.node_main import _in_rclpy_teardown

# A node run through run_node that publishes and takes its own large messages as fast as it can (SIGINT
# mostly lands while rclpy converts one), and whose destroy_node does its own clean-up (CLEANUP_S long, then a marker
# file) and then calls a function compiled as rclpy's node.py destroy_node that never returns when
# HANG is set: the shape of the hang seen in rclpy's Node.destroy_node.
NODE = textwrap.dedent("""
    import os, sys, threading, time
    from pathlib import Path
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray
    from virdas_ros.ros import node_main
    from virdas_ros.ros.topics import STREAM_QOS

    node_main.TEARDOWN_TIMEOUT_S = 0.5
    if os.environ.get("HANG_HOLDING_GIL"):  # rclpy's own destroy_node blocks in C with the GIL held
        import ctypes
        import rclpy.node
        node_main.TEARDOWN_TIMEOUT_S = 60.0  # the Python watchdog could not run anyway
        node_main.GIL_FREE_TEARDOWN_TIMEOUT_S = 0.5
        rclpy.node.Node.destroy_node = lambda self: ctypes.PyDLL(None).sleep(30)
    namespace = {}
    exec(compile("def destroy_node(event):\\n    event.wait()\\n", "/site-packages/rclpy/node.py", "exec"), namespace)

    class Echo(Node):
        def __init__(self):
            super().__init__("echo")
            self.publisher = self.create_publisher(Float64MultiArray, "/echo/samples", STREAM_QOS)
            self.create_subscription(Float64MultiArray, "/echo/samples", lambda message: None, STREAM_QOS)
            self.message = Float64MultiArray(data=[0.5] * 20_000)
            self.sent = 0
            self.create_timer(0.001, self.tick)

        def tick(self):
            self.sent += 1
            self.publisher.publish(self.message)
            if self.sent == 20:
                print("running", flush=True)

        def destroy_node(self):
            time.sleep(float(os.environ["CLEANUP_S"]))
            Path(os.environ["MARKER"]).write_text("cleaned up")
            if os.environ.get("HANG"):
                namespace["destroy_node"](threading.Event())
            super().destroy_node()

    sys.exit(node_main.run_node(Echo))
""")


def run_and_interrupt(ros_graph, tmp_path: Path, **env: str) -> tuple[int, str, float, Path]:
    """Start the node, SIGINT it once it runs; exit code, output, seconds from the signal to the exit, marker."""
    script, marker = tmp_path / "echo.py", tmp_path / f"cleaned_{len(list(tmp_path.iterdir()))}"
    script.write_text(NODE, encoding="utf-8")
    process = subprocess.Popen([sys.executable, str(script)], env={**ros_graph.env(), "MARKER": str(marker), **env},
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(process.stdout), daemon=True)
        reader.start()
        deadline = time.monotonic() + 60.0
        while not any("running" in line for line in lines):
            assert process.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.05)  # polling a child process's output, not synchronising nodes
        signalled_s = time.monotonic()
        process.send_signal(signal.SIGINT)
        code = process.wait(timeout=60.0)
        took_s = time.monotonic() - signalled_s
        reader.join(timeout=10.0)
        return code, "".join(lines), took_s, marker
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()


def test_ctrl_c_while_messages_are_taken_stops_the_node_cleanly_every_time(ros_graph, tmp_path):
    # Seen in a six-node graph before SIGINT was routed to rclpy's handler alone: Python's KeyboardInterrupt,
    # raised inside rclpy's conversion of a message being taken, made a node exit 1 with a RuntimeError
    # traceback in one stop of four. Rare in a single node; this checks the whole stop path of a busy one.
    for _ in range(3):
        code, output, _, marker = run_and_interrupt(ros_graph, tmp_path, CLEANUP_S="0")
        assert code == 0 and "Traceback" not in output, output
        assert marker.read_text() == "cleaned up"


def test_a_hung_rclpy_teardown_ends_the_process_after_the_nodes_own_clean_up(ros_graph, tmp_path):
    # The clean-up takes 1.5 s, three times the watchdog's 0.5 s: it is not cut short.
    code, output, took_s, marker = run_and_interrupt(ros_graph, tmp_path, CLEANUP_S="1.5", HANG="1")
    assert code == 0, output
    assert marker.read_text() == "cleaned up"
    assert "teardown did not finish within 0.5 s" in output, output
    assert took_s < 30.0, took_s  # it would never end without the watchdog


def test_a_teardown_hung_holding_the_gil_ends_the_process_too(ros_graph, tmp_path):
    # rclpy's destroy_node blocked in C for 30 s holding the GIL: the watchdog thread cannot run, the
    # native exit timer (0.5 s here) ends the process after the node's own clean-up, with exit code 0.
    code, output, took_s, marker = run_and_interrupt(ros_graph, tmp_path, CLEANUP_S="0.2", HANG_HOLDING_GIL="1")
    assert code == 0, output
    assert marker.read_text() == "cleaned up"
    assert "did not finish within 0.5 s and held Python's lock" in output, output
    assert took_s < 20.0, took_s  # without the timer: 30 s


def test_only_a_stack_inside_rclpy_counts_as_its_teardown():
    namespace: dict = {}
    exec(compile("def destroy_node(event):\n    event.wait()\n", "/site-packages/rclpy/node.py", "exec"), namespace)
    exec(compile("def close(event):\n    event.wait()\n", "/work/virdas_ros/nodes/session_recorder.py", "exec"), namespace)
    for function, expected in ((namespace["destroy_node"], True), (namespace["close"], False)):
        event = threading.Event()
        thread = threading.Thread(target=function, args=(event,))
        thread.start()
        try:
            deadline = time.monotonic() + 10.0
            while thread.ident not in sys._current_frames() and time.monotonic() < deadline:
                time.sleep(0.01)
            frame = sys._current_frames()[thread.ident]
            # the thread is blocked in event.wait (threading.py) called from the function under test
            assert _in_rclpy_teardown(frame) is expected
        finally:
            event.set()
            thread.join()
