"""The hinge-door session in real-time mode on a machine too slow for the physics: every step is made
to cost 1.25 ms of CPU, so the 1 kHz physics cannot keep real time on any machine.

One executor serves the whole composed graph; were a physics tick to catch up many steps per
wake-up while the stiffness controller takes one 10 ms hand pose, the simulation would run ahead of
the hand, the poses would wait long enough to pass for tracker dropouts, and the session would end
before the glove opened. The composed graph lets a tick catch up a few input periods at most
(``CATCH_UP_INPUT_PERIODS``), so the physics and the input slow down together. (The subject is wall
time: this session runs --real-time.)
"""

import math
import time
from pathlib import Path

from virdas_ros.session.graph import CATCH_UP_INPUT_PERIODS, ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "hinge_slider.yaml"
BAG = REPOSITORY / "bags" / "hinge_door.mcap"
POST_AXIS_XY_M = (-0.08, 0.02)
STEP_COST_S = 0.00125  # 1.25 times what a 1 ms step may cost in real time
STEPS_PER_HAND_POSE = 10  # 1 kHz physics, 100 Hz hand poses


def angle_deg(point) -> float:
    return math.degrees(math.atan2(point[1] - POST_AXIS_XY_M[1], point[0] - POST_AXIS_XY_M[0]))


def test_an_overloaded_physics_slows_down_with_the_hand_instead_of_running_ahead(ros_graph, tmp_path):
    graph = ComposedGraph(GraphOptions(scene=SCENE, bag=BAG, record=tmp_path / "session.mcap", real_time=True,
                                       experience_table=tmp_path / "experience.json"), ros_graph.context)
    physics, controller = graph.nodes["physics"], graph.nodes["stiffness_controller"]
    engine_step, advance = physics.engine.step, physics.advance
    steps_per_tick: list[int] = []

    def costly_step(*args, **kwargs):
        done = time.perf_counter() + STEP_COST_S
        result = engine_step(*args, **kwargs)
        while time.perf_counter() < done:  # CPU load, as another job on the machine would take
            pass
        return result

    def counted_advance(steps: int) -> None:
        steps_per_tick.append(steps)
        advance(steps)

    physics.engine.step, physics.advance = costly_step, counted_advance
    try:
        start = physics.engine.part2world("door")[:3, 3].copy()
        graph.run(drain_timeout_s=30.0)
        behind = physics.steps_behind
        handled = controller.hand_poses_received
    finally:
        graph.close()
    assert behind > 1000  # the premise: the physics could not keep real time (> 1 s behind)
    assert handled == 701  # every hand pose of the recording, before the graph stopped
    session = read_session(tmp_path / "session.mcap")
    grasps = [e for e in session.events if e.kind in ("grasped", "ungrasped")]
    assert [e.kind for e in grasps] == ["grasped", "ungrasped"], [e.message for e in grasps]
    assert "glove opened" in grasps[1].message  # not a tracker timeout
    # The door follows the hand as when the machine keeps up (the hand swung 60 degrees; 51 at
    # the release in runs here at load 3 to 7, as without the overload; the same band as
    # test_hinge_session).
    swung_deg = angle_deg(session.pose_at(grasps[1].time_s)["door"][0]) - angle_deg(start)
    assert 35.0 < swung_deg < 80.0, swung_deg
    # How: no tick simulated more than the catch-up allowance of hand pose periods.
    assert max(steps_per_tick) <= CATCH_UP_INPUT_PERIODS * STEPS_PER_HAND_POSE
