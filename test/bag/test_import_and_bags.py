"""`virdas bag import` keeps file timestamps and converts units; the shipped bags are small, current and right."""

import importlib.util
import sys
from pathlib import Path

import pytest
from geometry_msgs.msg import PoseStamped
from rclpy.serialization import deserialize_message

from virdas_msgs.msg import GraspState
from virdas_ros.bag.reader import BagReader
from virdas_ros.cli.main import main

REPOSITORY = Path(__file__).resolve().parents[2]


def load_make_bags():
    spec = importlib.util.spec_from_file_location("make_bags", REPOSITORY / "tools" / "make_bags.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["make_bags"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_import_tum_in_millimetres_y_up_with_a_glove_file(tmp_path, capsys) -> None:
    trajectory = tmp_path / "hand.tum"
    trajectory.write_text("# t x y z qx qy qz qw\n1700000000.00 0 100 0 0 0 0 1\n1700000000.01 0 90 0 0 0 0 1\n")
    glove = tmp_path / "glove.csv"
    glove.write_text("t,index,middle\n1700000000.00,10,10\n1700000000.01,80,80\n")
    output = tmp_path / "imported.mcap"
    assert main(["bag", "import", str(trajectory), "-o", str(output), "--position-unit", "mm",
                 "--axis-convention", "y_up", "--glove", str(glove), "--glove-unit", "deg"]) == 0
    assert "wrote 6 messages" in capsys.readouterr().out
    messages = list(BagReader(output).messages())
    poses = [(m.log_time_ns, deserialize_message(m.data, PoseStamped)) for m in messages if m.topic == "/hand/pose"]
    assert [t for t, _ in poses] == [1_700_000_000_000_000_000, 1_700_000_000_010_000_000]
    assert poses[1][1].header.stamp.sec == 1_700_000_000 and poses[1][1].header.stamp.nanosec == 10_000_000
    assert poses[0][1].pose.position.z == pytest.approx(0.100) and poses[1][1].pose.position.z == pytest.approx(0.090)
    grasps = [deserialize_message(m.data, GraspState) for m in messages if m.topic == "/glove/grasp"]
    assert [g.grasping for g in grasps] == [False, True]


def test_import_of_a_malformed_file_is_one_line_naming_file_and_line(tmp_path, capsys) -> None:
    trajectory = tmp_path / "bad.csv"
    trajectory.write_text("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n0.1,0,0,0,0,0,1\n")
    assert main(["bag", "import", str(trajectory), "-o", str(tmp_path / "out.mcap")]) == 2
    err = capsys.readouterr().err
    assert "bad.csv:3: expected 8 comma-separated values" in err and "Traceback" not in err
    assert not (tmp_path / "out.mcap").exists()


def test_shipped_bags_are_small_and_regenerate_identically() -> None:
    make_bags = load_make_bags()
    for name in make_bags.SESSIONS:
        path = REPOSITORY / "bags" / f"{name}.mcap"
        assert path.stat().st_size < 2 * 1024 * 1024
    assert make_bags.main(["--check"]) == 0


def test_peg_in_hole_bag_grasps_beside_the_block_inserts_down_and_releases() -> None:
    reader = BagReader(REPOSITORY / "bags" / "peg_in_hole.mcap")
    poses, grasps = [], []
    for m in reader.messages():
        if m.topic == "/hand/pose":
            poses.append((m.log_time_ns, deserialize_message(m.data, PoseStamped).pose.position))
        elif m.topic == "/glove/grasp":
            grasps.append((m.log_time_ns, deserialize_message(m.data, GraspState).grasping))
    # Starts at the peg standing beside the block, ends 3 mm below its seat over the hole.
    assert (poses[0][1].x, poses[0][1].y, poses[0][1].z) == pytest.approx((0.05, 0.0, 0.015))
    assert (poses[-1][1].x, poses[-1][1].y, poses[-1][1].z) == pytest.approx((0.0, 0.0, 0.022))
    onset = next(t for t, g in grasps if g)
    release = next(t for t, g in grasps if t > onset and not g)
    moving = [t for (t, p), (_, q) in zip(poses, poses[1:]) if abs(p.z - q.z) + abs(p.x - q.x) > 1e-9]
    assert onset < moving[0] and moving[-1] < release  # the hand moves only while grasping
