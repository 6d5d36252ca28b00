"""Damaged recordings: truncated, corrupt, not MCAP at all; info, play and recover say what is wrong, never a traceback."""

import subprocess
import sys
from pathlib import Path

import pytest

from virdas_ros.bag.reader import BagReader
from virdas_ros.bag.recover import recover
from virdas_ros.cli.main import main
from virdas_ros.core.errors import BagError


@pytest.fixture
def chunked_bag(tmp_path, bag_writer) -> Path:
    """400 messages in many small uncompressed chunks."""
    path = tmp_path / "chunked.mcap"
    bag_writer(path, chunk_size_bytes=4096, compression="none")
    return path


def truncated_copy(path: Path, fraction: float) -> Path:
    data = path.read_bytes()
    out = path.with_name(f"cut_{int(fraction * 100)}.mcap")
    out.write_bytes(data[: int(len(data) * fraction)])
    return out


@pytest.mark.parametrize("fraction", [0.3, 0.61, 0.97])
def test_truncated_file_yields_its_readable_part_and_says_so(chunked_bag, fraction) -> None:
    cut = truncated_copy(chunked_bag, fraction)
    reader = BagReader(cut)
    messages = list(reader.messages())
    assert not reader.complete
    assert reader.problems and ("truncated" in reader.problems[0] or "without a footer" in reader.problems[0])
    assert 0 < len(messages) <= 400
    # messages come whole and in order: the first n of each topic
    poses = [m for m in messages if m.topic == "/hand/pose"]
    assert [m.log_time_ns for m in poses] == sorted(m.log_time_ns for m in poses)


def test_info_on_a_truncated_file_prints_the_readable_part_and_exits_1(chunked_bag, capsys) -> None:
    cut = truncated_copy(chunked_bag, 0.5)
    assert main(["bag", "info", str(cut)]) == 1
    out = capsys.readouterr().out
    assert "INCOMPLETE (readable part shown)" in out and "warning: cut_50.mcap: truncated at byte" in out
    assert "virdas bag recover" in out


def test_corrupt_chunk_is_skipped_by_crc_and_the_rest_still_reads(chunked_bag, tmp_path) -> None:
    data = bytearray(chunked_bag.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 16] = bytes(b ^ 0xFF for b in data[middle:middle + 16])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    reader = BagReader(damaged)
    count = sum(1 for _ in reader.messages())
    assert reader.problems, "the damage must be reported"
    assert any("CRC" in p or "damaged" in p for p in reader.problems)
    assert 300 < count < 400  # one chunk (about 40 messages) lost, the others read


def test_recover_rewrites_a_truncated_file_as_a_complete_one(chunked_bag, tmp_path, capsys) -> None:
    cut = truncated_copy(chunked_bag, 0.7)
    readable = sum(1 for _ in BagReader(cut).messages())
    out = tmp_path / "fixed.mcap"
    assert main(["bag", "recover", str(cut), "-o", str(out)]) == 0
    assert f"recovered {readable} messages on 2 topics" in capsys.readouterr().out
    scan = BagReader(out).scan()
    assert scan.complete and scan.problems == [] and scan.message_count == readable
    assert scan.metadata["rosbag2"]["ros_distro"] == "jazzy"
    with pytest.raises(BagError, match="exists already"):
        recover(cut, out)


@pytest.mark.parametrize("content, match", [
    (b"", "is not an MCAP file"),
    (b"t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n", "is not an MCAP file"),
])
def test_not_an_mcap_file_is_one_line_exit_2(tmp_path, capsys, content, match) -> None:
    path = tmp_path / "notes.mcap"
    path.write_bytes(content)
    assert main(["bag", "info", str(path)]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and "Traceback" not in err


def test_missing_file_is_one_line_exit_2(tmp_path, capsys) -> None:
    assert main(["bag", "info", str(tmp_path / "none.mcap")]) == 2
    assert "does not exist" in capsys.readouterr().err


def play(ros_graph, path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "virdas_ros.cli.main", "bag", "play", str(path), "--rate", "50"],
                          env=ros_graph.env(), capture_output=True, text=True, timeout=60)


def test_play_of_garbage_and_of_a_truncated_file(ros_graph, chunked_bag, tmp_path) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x89MCAP0\r\n" + b"\x06" + (10**12).to_bytes(8, "little"))
    result = play(ros_graph, garbage)
    assert result.returncode == 2 and "holds no readable messages" in result.stderr
    assert "Traceback" not in result.stderr
    cut = truncated_copy(chunked_bag, 0.5)
    readable = sum(1 for _ in BagReader(cut).messages())
    result = play(ros_graph, cut)
    assert result.returncode == 1, result.stderr
    assert "is incomplete: playing its readable part" in result.stderr
    assert f"published {readable} messages" in result.stderr
    assert "Traceback" not in result.stderr
