"""The PM QoS request: written as the kernel reads it, held while inside, given up on the way out;
an unusable device is reported, not raised. A regular file stands in for /dev/cpu_dma_latency."""

from __future__ import annotations

import os
import struct
import subprocess
import sys

import pytest

from virdas_ros.session.cpu_latency import (
    CPU_DMA_LATENCY, MAX_REQUEST_US, checked_request_us, cpu_wakeup_latency_held, current_request_us,
)


def test_the_request_is_a_native_signed_32_bit_value_written_once_and_held_until_the_end(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with cpu_wakeup_latency_held(25, device) as request:
        assert request.held and request.reason == ""
        assert device.read_bytes() == struct.pack("=i", 25)
        assert current_request_us(device) == 25
        assert "held at 25 us" in request.text()
    assert current_request_us(device) == 25  # a regular file keeps it; the kernel drops it when the file closes


def test_a_device_that_cannot_be_opened_is_a_request_not_held_with_the_reason_and_the_graph_goes_on(tmp_path):
    with cpu_wakeup_latency_held(0, tmp_path / "missing" / "cpu_dma_latency") as request:
        assert not request.held
        assert "does not exist" in request.reason
        assert "not held" in request.text() and "idle policy" in request.text()
    read_only = tmp_path / "read_only"
    read_only.write_bytes(b"")
    read_only.chmod(0o444)
    if os.geteuid() == 0:  # root writes a read-only file anyway: a directory cannot be opened for writing
        with cpu_wakeup_latency_held(0, tmp_path) as request:
            assert not request.held and str(tmp_path) in request.reason
    else:
        with cpu_wakeup_latency_held(0, read_only) as request:
            assert not request.held and "no permission" in request.reason
    assert current_request_us(tmp_path / "missing") is None


@pytest.mark.parametrize("value", [-1, MAX_REQUEST_US + 1, 1.5, True, "0"])
def test_a_value_the_kernel_does_not_take_is_refused_before_anything_is_opened(value, tmp_path):
    device = tmp_path / "cpu_dma_latency"
    with pytest.raises(ValueError, match="integer from 0"):
        with cpu_wakeup_latency_held(value, device):
            pass
    assert not device.exists()
    assert checked_request_us(0) == 0 and checked_request_us(MAX_REQUEST_US) == MAX_REQUEST_US


def test_virdas_cpu_latency_refuses_a_bad_value_with_one_line_and_exit_code_2():
    result = subprocess.run([sys.executable, "-m", "virdas_ros.cli.main", "cpu-latency", "--us", "-5"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [
        f"error: CPU wake-up latency must be an integer from 0 to {MAX_REQUEST_US} us, got -5"]


@pytest.mark.skipif(not os.access(CPU_DMA_LATENCY, os.W_OK), reason="needs write access to /dev/cpu_dma_latency")
def test_on_this_machine_the_kernel_applies_the_request_while_the_command_runs_and_drops_it_after_ctrl_c():
    before = current_request_us()
    process = subprocess.Popen([sys.executable, "-m", "virdas_ros.cli.main", "cpu-latency", "--us", "7"],
                               stdout=subprocess.PIPE, text=True)
    try:
        assert process.stdout is not None
        assert process.stdout.readline().startswith("CPU wake-up latency held at 7 us")
        assert process.stdout.readline().startswith("in effect: ")
        assert current_request_us() == min(7, before if before is not None else 7)
    finally:
        process.send_signal(2)
        assert process.wait(timeout=30) == 0
    assert current_request_us() == before
