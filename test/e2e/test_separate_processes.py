"""The same session run as separate processes, on simulated time, gives the composed graph's result."""

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from virdas_ros.session.launch import ProcessGraph
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
BAG = REPOSITORY / "bags" / "peg_in_hole.mcap"
SEATED_PEG_POSITION_M = np.array([0.0, 0.0, 0.025])


def test_the_peg_session_as_one_process_per_node_ends_assembled_like_the_composed_one(ros_graph, tmp_path):
    record = tmp_path / "session.mcap"
    scene = str(SCENE)
    graph = ProcessGraph({
        "session_recorder": {"output": str(record), "all": True},
        "constraint_manager": {"scene": scene},
        "stiffness_controller": {"scene": scene, "experience_table": str(tmp_path / "experience.json")},
        "physics": {"scene": scene},
        # The player waits until the recorder has had time to discover every topic; the clock runs
        # 1 s on after the last message, for the peg to settle.
        "bag_player": {"bag": str(BAG), "delay_s": 4.0, "lockstep_tail_s": 1.0},
    }, tmp_path / "logs", env=ros_graph.env(), simulated_time=True)
    graph.start()
    try:
        # The player exits when the recording and the tail have played (a deadline, not a pace: on
        # simulated time the graph takes what it needs).
        player = next(p.process for p in graph.processes if p.name == "bag_player")
        assert ros_graph.spin_until(lambda: player.poll() is not None, 240.0)
        assert player.poll() == 0, (tmp_path / "logs" / "bag_player.log").read_text()
        ros_graph.spin_for(0.5)  # the last states reach the recorder
    finally:
        codes = graph.stop()
    assert all(code == 0 for code in codes.values()), "\n".join(  # text, not a dict: pytest would shorten it
        f"--- {name} exited {code}:\n{graph.node(name).log_excerpt()}" for name, code in codes.items() if code)

    session = read_session(record)
    final_peg_m = session.part_positions_m["peg"][-1]
    assert np.linalg.norm(final_peg_m - SEATED_PEG_POSITION_M) < 1.0e-3, final_peg_m
    axis = Rotation.from_quat(session.part_quaternions_xyzw["peg"][-1]).apply([0.0, 0.0, 1.0])
    assert axis[2] > np.cos(np.radians(1.0))
    joints = [(e.kind, e.joint_type) for e in session.events if e.kind in ("joint_formed", "joint_changed")]
    assert joints[:2] == [("joint_formed", "cylindrical"), ("joint_changed", "revolute")]
    assert session.topic_counts["/hand/pose"] == 851
