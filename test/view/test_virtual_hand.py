"""The virtual hand driven through the page's websocket, as the page does: grasp the peg with the G key,
drag the gizmo to carry it over the hole and push it in to its seat, release with the button; the joints
form as with the recorded session, and the recorder records the hand and glove topics like any driver's.
The view is a process of its own, as `virdas run --virtual-hand` starts it: the test talks to it over its
websocket and its topics only."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from virdas_ros.core.grasp import smoothstep
from virdas_ros.session.graph import ComposedGraph, GraphOptions
from virdas_ros.report.session import read_session
from virdas_ros.testing.viser_client import ViserClient

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
# The path of the recorded peg session (tools/make_bags.py): up 40 mm, over the hole, down into it.
WAYPOINTS_M = np.array([(0.05, 0.0, 0.015), (0.05, 0.0, 0.055), (0.0, 0.0, 0.055), (0.0, 0.0, 0.022)])
MOVE_S = (1.0, 1.5, 2.0)
DRAG_PERIOD_S = 0.02  # a mouse drag reports about 50 poses a second


def hand_path_m(elapsed_s: float) -> np.ndarray:
    for start, end, duration_s in zip(WAYPOINTS_M[:-1], WAYPOINTS_M[1:], MOVE_S):
        if elapsed_s < duration_s:
            return start + float(smoothstep(elapsed_s / duration_s)) * (end - start)
        elapsed_s -= duration_s
    return WAYPOINTS_M[-1]


def test_a_mouse_assembles_the_peg(ros_graph, port, tmp_path):
    record = tmp_path / "session.mcap"
    graph = ComposedGraph(GraphOptions(scene=SCENE, record=record, experience_table=tmp_path / "experience.json",
                                       view={"port": port, "virtual_hand": True}), ros_graph.context)
    try:
        assert "tracker_driver" not in graph.nodes and "glove_driver" not in graph.nodes and "web_view" not in graph.nodes
        view, stiffness, physics = graph.view_process, graph.nodes["stiffness_controller"], graph.nodes["physics"]
        assert view is not None and view.process.poll() is None
        with ViserClient(view.url) as page:
            page.wait_for("TransformControlsMessage", name="/virtual_hand")
            assert graph.spin_until(lambda: set(stiffness.parts) <= set(stiffness.part_states), timeout_s=30)

            page.press_hotkey("G")  # the hand starts at the peg: close it
            assert graph.spin_until(lambda: stiffness.held == "peg", timeout_s=30), stiffness.held

            # Drag the gizmo along the path; the graph spins between two reports of the mouse.
            elapsed_s = 0.0
            while elapsed_s <= sum(MOVE_S) + 0.5:
                page.drag_gizmo("/virtual_hand", hand_path_m(elapsed_s))
                graph.spin_for(DRAG_PERIOD_S)
                elapsed_s += DRAG_PERIOD_S
            assert graph.spin_until(lambda: "block__peg" in physics.engine.joints, timeout_s=30), physics.engine.joints
            # The hand rests below the seat (the gizmo stays where it was dropped): the spring pushes
            # the peg down its hole until the seat is captured and the joint becomes revolute.
            def seated() -> bool:
                joint = physics.engine.joints.get("block__peg")
                return joint is not None and joint.type == "revolute"

            assert graph.spin_until(seated, timeout_s=120), physics.engine.part2world("peg")[:3, 3]

            page.click_button("Grasp / release (G)")
            assert graph.spin_until(lambda: stiffness.held is None, timeout_s=30)
            graph.spin_for(1.0)
            peg2world = physics.engine.part2world("peg")
            joints = {name: joint.type for name, joint in physics.engine.joints.items()}
    finally:
        graph.close()
    assert view.process.returncode == 0, list(view.output.lines)[-20:]  # stopped by SIGINT, cleanly
    hand_published = view.hand_published  # from the view's stop line
    assert hand_published is not None, list(view.output.lines)[-20:]

    assert joints == {"block__peg": "revolute"}, joints  # as with the recorded session
    # Seated: on the hole's axis, its lower end (15 mm below its centre) on the hole's bottom (z = 10 mm),
    # within the capture distance (1 mm) that made the seat.
    np.testing.assert_allclose(peg2world[:3, 3], [0.0, 0.0, 0.025], atol=1.0e-3)

    session = read_session(record)
    kinds = [event.kind for event in session.events]
    assert "grasped" in kinds and "joint_formed" in kinds and "ungrasped" in kinds, kinds
    assert kinds.index("grasped") < kinds.index("joint_formed") < kinds.index("ungrasped")
    from virdas_ros.bag.reader import BagReader

    topics = BagReader(record).scan().topics
    for topic in ("/hand/pose", "/glove/grasp", "/glove/joint_states"):
        assert topics[topic].message_count > 100, (topic, topics.get(topic))
    # Recorded from (about) the first pose: the graph starts once the recorder records the view's topics,
    # and the view starts with the graph; at most its first 2 s (100 poses a second) can come before that.
    recorded = topics["/hand/pose"].message_count
    assert hand_published - 200 <= recorded <= hand_published, (recorded, hand_published)
