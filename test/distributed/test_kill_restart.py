"""Every node of a running session killed with SIGKILL and restarted in turn: the session goes on.

One process per node (``virdas_ros.launch.ProcessGraph``), as on a real set-up. The "devices"
are a bag player playing a peg-in-hole recording on the device topics (``/mocap/hand/pose``,
``/glove/raw_joint_states``); the tracker and glove drivers relay them, so they can be killed
like any other node. The recording has two long holds: the peg lifted in the air (the physics
is killed there: it must resume with the peg in the air, from its checkpoint, not back on the
table), and the peg seated in the hole (the other nodes are killed there in turn). Each kill is
followed by its node's own recovery check; at the end the peg must be assembled as in an
undisturbed session, and every process must stop cleanly.

An in-process observer on the same ROS domain watches the topics; every wait is a spin until a
condition or a deadline.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped, WrenchStamped
from std_srvs.srv import SetBool

from virdas_msgs.msg import AssemblyEvent, GraspState, JointSpecArray, PartStateArray
from virdas_ros.bag.importer import write_session
from virdas_ros.bag.reader import BagReader
from virdas_ros.core.grasp import GraspDetector, SyntheticGlove
from virdas_ros.core.trajectory import WaypointMotion, sample_motion
from virdas_ros.launch import ProcessGraph
from virdas_ros.physics.checkpoint import read_checkpoint, scene_digest
from virdas_ros.ros.subscriptions import take_waiting
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS, EVENT_QOS, GLOVE_GRASP, HAND_POSE, HAND_WRENCH, JOINT_SPECS, LATCHED_QOS, PART_STATES, STREAM_QOS,
)

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = str(REPOSITORY / "scenes" / "peg_in_hole.yaml")
SEATED_PEG_POSITION_M = np.array([0.0, 0.0, 0.025])
RESTING_PEG_Z_M = 0.015  # where the scene puts the peg, and where a physics restarted from the scene would
DEVICE_POSE_TOPIC = "/mocap/hand/pose"
DEVICE_GLOVE_TOPIC = "/glove/raw_joint_states"
# A restart on a loaded 2-core machine: Python, rclpy, PyBullet, numba's cached kernel, discovery. Measured
# (load average 8 to 13 from other jobs): the physics process alone took 10 s from its start to its node
# being built (cProfile: 15 s of imports and 9 s loading numba's cache, under that load); beside the
# running graph the restarted physics published its first state 19.9 s and 20.5 s after the kill (wait()
# prints each wait), and once not within 25 s. 45 s.
RECOVERY_DEADLINE_S = 45.0


def write_long_session(path: Path) -> float:
    """Grasp the peg beside the block, lift it, hold it up 25 s, carry it over the hole, insert, hold 30 s, release.

    The lifted hold outlasts a physics restart (up to about 20 s measured on a loaded 2-core machine, see
    RECOVERY_DEADLINE_S): the restarted physics must find the hand where the peg was, not already over the hole.

    Repeated waypoints make the long holds (a move between equal points stands still). Returns
    the recording's length [s].
    """
    beside, up = (0.05, 0.0, 0.015), (0.05, 0.0, 0.055)
    over, seated = (0.0, 0.0, 0.055), (0.0, 0.0, 0.022)
    motion = WaypointMotion(waypoints_m=(beside, up, up, over, seated, seated), move_s=(1.0, 25.0, 1.5, 2.0, 30.0),
                            hold_s=0.5, start_s=1.0, total_duration_s=64.0)
    trajectory = sample_motion(motion, 100.0)
    glove = SyntheticGlove(grasp_time_s=0.8, release_time_s=62.5, total_duration_s=motion.duration_s)
    positions_rad = np.array([glove.positions_at(float(t)) for t in trajectory.times_s])
    write_session(path, trajectory, (trajectory.times_s, glove.joint_names, positions_rad),
                  time_offset_s=1_735_689_600.0, detector=GraspDetector())
    return motion.duration_s


@dataclass
class Heard:
    """A message and the observer's wall time (time.monotonic) when it arrived."""

    at_s: float
    message: object


class Observer:
    """Subscribes to the session's topics and keeps what it hears, with receive times."""

    def __init__(self, graph) -> None:
        self.graph = graph
        self.node = graph.create_node("kill_restart_observer")
        self.heard: dict[str, list[Heard]] = {}
        self._subscriptions: dict[str, object] = {}
        for topic, message_type, qos in ((PART_STATES, PartStateArray, STREAM_QOS), (HAND_POSE, PoseStamped, STREAM_QOS),
                                         (HAND_WRENCH, WrenchStamped, STREAM_QOS), (GLOVE_GRASP, GraspState, STREAM_QOS),
                                         (JOINT_SPECS, JointSpecArray, LATCHED_QOS),
                                         (ASSEMBLY_EVENTS, AssemblyEvent, EVENT_QOS)):
            self.heard[topic] = []
            self._subscriptions[topic] = self.node.create_subscription(message_type, topic, self._keeper(topic), qos)

    def _keeper(self, topic: str):
        # Everything waiting is taken at once: at one message per wake-up an observer falls seconds
        # behind six streams on a loaded machine, and its "last part state" is then an old one.
        def keep(message) -> None:
            now_s = time.monotonic()
            self.heard[topic].append(Heard(now_s, message))
            self.heard[topic].extend(Heard(now_s, waiting) for waiting in take_waiting(self._subscriptions[topic]))
        return keep

    def since(self, topic: str, at_s: float) -> list:
        return [h.message for h in self.heard[topic] if h.at_s > at_s]

    def peg(self, states: PartStateArray):
        return next(p for p in states.parts if p.name == "peg")

    def last_peg(self):
        return self.peg(self.heard[PART_STATES][-1].message) if self.heard[PART_STATES] else None

    def events(self, kind: int, since_s: float = -1.0, source: str | None = None) -> list[AssemblyEvent]:
        return [e for e in self.since(ASSEMBLY_EVENTS, since_s) if e.kind == kind and (source is None or e.source == source)]

    def wait(self, condition, what: str, timeout_s: float = RECOVERY_DEADLINE_S) -> None:
        started_s = time.monotonic()
        assert self.graph.spin_until(condition, timeout_s), f"{what} (waited {timeout_s:g} s)"
        # The margins above come from these figures (printed with -s).
        print(f"\n{time.monotonic() - started_s:6.2f} s until not: {what}", end="")


def test_each_node_killed_and_restarted_in_turn_and_the_session_goes_on(ros_graph, tmp_path):
    device_bag = tmp_path / "devices.mcap"
    write_long_session(device_bag)
    first_recording, second_recording = tmp_path / "session.mcap", tmp_path / "session.after_kill.mcap"
    graph = ProcessGraph({
        "session_recorder": {"output": str(first_recording), "all": True},
        "constraint_manager": {"scene": SCENE},
        "stiffness_controller": {"scene": SCENE, "experience_table": str(tmp_path / "experience.json")},
        "physics": {"scene": SCENE},
        "tracker_driver": {"source": "relay", "input_topic": DEVICE_POSE_TOPIC},
        "glove_driver": {"source": "relay", "input_topic": DEVICE_GLOVE_TOPIC},
        "bag_player": {"bag": str(device_bag), "start_paused": True, "topics": ["/hand/pose", "/glove/joint_states"],
                       "remap": [f"/hand/pose:={DEVICE_POSE_TOPIC}", f"/glove/joint_states:={DEVICE_GLOVE_TOPIC}"]},
    }, tmp_path / "logs", env=ros_graph.env())
    observer = Observer(ros_graph)

    def logs() -> str:
        return "\n".join(f"--- {p.name}\n{p.log_path.read_text()[-1500:]}" for p in graph.processes)

    graph.start()
    try:
        # Play once the graph is up: part states flow, the drivers listen on the device topics.
        observer.wait(lambda: observer.heard[PART_STATES] and observer.node.count_subscribers(DEVICE_POSE_TOPIC) > 0
                      and observer.node.count_subscribers(DEVICE_GLOVE_TOPIC) > 0
                      and observer.node.count_publishers(HAND_WRENCH) > 0, "the graph did not come up", 60.0)
        set_paused = observer.node.create_client(SetBool, "/bag_player/set_paused")
        observer.wait(lambda: set_paused.service_is_ready(), "the player's set_paused service", 30.0)
        resumed = set_paused.call_async(SetBool.Request(data=False))
        observer.wait(lambda: resumed.done(), "the player did not answer set_paused")

        # 1. Physics, with the peg held up in the air.
        # Killed once the peg hangs still in the hand: the checkpoint is up to 0.1 s old, and from
        # a moving peg that would be centimetres.
        def lifted_and_still() -> bool:
            peg = observer.last_peg()
            return (peg is not None and peg.grasped and peg.pose.position.z > 0.045
                    and np.linalg.norm([peg.twist.linear.x, peg.twist.linear.y, peg.twist.linear.z]) < 0.02)
        observer.wait(lifted_and_still, f"the peg was not lifted and still: {observer.last_peg()}", 40.0)
        before = observer.last_peg()
        killed_at = time.monotonic()
        assert graph.kill("physics") == -9
        # What the restart resumes from: the last checkpoint (every 0.1 s) of the killed process.
        checkpoint = read_checkpoint(tmp_path / "logs" / "physics.checkpoint.json", scene_digest(SCENE))
        peg_index = checkpoint.state.names.index("peg")
        checkpoint_com_m = checkpoint.state.positions_m[peg_index]
        before_com_m = np.array([before.com.x, before.com.y, before.com.z])
        assert np.linalg.norm(checkpoint_com_m - before_com_m) < 0.005, (checkpoint_com_m, before_com_m)
        graph.restart("physics")
        observer.wait(lambda: observer.since(PART_STATES, killed_at + 0.5), "the restarted physics publishes no states")
        after = observer.peg(observer.since(PART_STATES, killed_at + 0.5)[0])
        # From its checkpoint, not from the scene: the peg is still up in the air. (Not compared
        # more closely: the first state this observer hears may come a second after the resume,
        # and the peg hangs on the soft, delay-clamped spring with the velocity it had.)
        assert after.pose.position.z > RESTING_PEG_Z_M + 0.02, (before.pose.position, after.pose.position)
        assert "resumed from checkpoint" in graph.node("physics").log_path.read_text()

        # Then the peg is carried over the hole, inserted and seated, with the revolute joint.
        # Seated in the graph, not only in the manager: the physics has realized the revolute joint
        # (its log says the insert's joint changed). Killed before that, the manager can take the
        # joint spec with it (on a loaded machine the physics once never got it, and the peg,
        # still on a sliding joint, floated up off its seat).
        def seated() -> bool:
            peg = observer.last_peg()
            specs = observer.heard[JOINT_SPECS]
            return (peg is not None and peg.grasped and specs and any(j.type == "revolute" for j in specs[-1].message.joints)
                    and np.linalg.norm([peg.pose.position.x, peg.pose.position.y, peg.pose.position.z - 0.025]) < 1.5e-3
                    and "changed ['block__peg']" in graph.node("physics").log_path.read_text())
        observer.wait(seated, f"the peg was not seated and held: {observer.last_peg()}", 40.0)
        joints_before = {(j.name, j.type, j.parent, j.child) for j in observer.heard[JOINT_SPECS][-1].message.joints}

        # 2. The constraint manager: the new one re-captures from live part states and publishes the same joints.
        killed_at = time.monotonic()
        graph.kill("constraint_manager")
        graph.restart("constraint_manager")
        observer.wait(lambda: observer.since(JOINT_SPECS, killed_at), "the restarted manager published no joint specs")
        observer.wait(lambda: {(j.name, j.type, j.parent, j.child) for j in observer.since(JOINT_SPECS, killed_at)[-1].joints}
                      == joints_before, f"joints after the restart differ from {joints_before}")

        # 3. The stiffness controller: the new one grasps the peg again (the glove is still closed).
        killed_at = time.monotonic()
        graph.kill("stiffness_controller")
        graph.restart("stiffness_controller")
        observer.wait(lambda: observer.events(AssemblyEvent.KIND_GRASPED, killed_at), "no grasp after the restart")
        assert observer.events(AssemblyEvent.KIND_GRASPED, killed_at)[-1].parts == ["peg"]
        observer.wait(lambda: any(w.header.frame_id == "peg" for w in observer.since(HAND_WRENCH, killed_at + 0.2)),
                      "no wrench on the peg after the restart")

        # 4. The tracker driver: the controller lets go while it is silent, and grasps again when poses return.
        killed_at = time.monotonic()
        graph.kill("tracker_driver")
        observer.wait(lambda: observer.events(AssemblyEvent.KIND_UNGRASPED, killed_at), "no release while the tracker is dead")
        assert "silent" in observer.events(AssemblyEvent.KIND_UNGRASPED, killed_at)[0].message
        restarted_at = time.monotonic()
        graph.restart("tracker_driver")
        observer.wait(lambda: observer.since(HAND_POSE, restarted_at) and observer.events(AssemblyEvent.KIND_GRASPED, restarted_at),
                      "no hand poses or no grasp after the tracker's restart")

        # 5. The glove driver: the grasp holds through its outage (no glove message is no release).
        killed_at = time.monotonic()
        graph.kill("glove_driver")
        graph.restart("glove_driver")
        observer.wait(lambda: observer.since(GLOVE_GRASP, killed_at), "the restarted glove driver publishes no grasp state")
        assert observer.since(GLOVE_GRASP, killed_at)[0].grasping
        assert not [e.message for e in observer.events(AssemblyEvent.KIND_UNGRASPED, killed_at) if "glove" in e.message]

        # 6. The recorder: the killed file is readable to its last flush; the new one records the rest.
        recorder_killed_wall_ns = time.time_ns()
        graph.kill("session_recorder")
        graph.restart("session_recorder", output=str(second_recording))
        observer.wait(lambda: second_recording.exists(), "the restarted recorder opened no file")
        running = graph.poll()
        assert all(code is None for code in running.values()), running

        # The hand opens, the player ends; the peg stays seated.
        player = graph.node("bag_player").process
        observer.wait(lambda: player.poll() is not None, "the recording did not finish playing", 60.0)
        assert player.returncode == 0
        observer.wait(lambda: any("glove opened" in e.message for e in observer.events(AssemblyEvent.KIND_UNGRASPED)),
                      "no release at the end")
        ros_graph.spin_for(1.0)  # the peg settles after the release: the assertion below is on where it rests
    finally:
        codes = graph.stop()
    assert all(code == 0 for code in codes.values()), (codes, logs())

    final = observer.last_peg()
    final_m = np.array([final.pose.position.x, final.pose.position.y, final.pose.position.z])
    assert np.linalg.norm(final_m - SEATED_PEG_POSITION_M) < 1.0e-3, final_m
    assert not observer.events(AssemblyEvent.KIND_ROLLBACK), [e.message for e in observer.events(AssemblyEvent.KIND_ROLLBACK)]

    # The killed recording: readable up to its last flush, and it covers the session up to the kill.
    first = BagReader(first_recording).scan()
    assert not first.complete  # killed: no footer; the readable part is reported, not raised
    assert first.topics["/parts/states"].message_count > 100
    last_recorded_ns = max(m.log_time_ns for m in BagReader(first_recording).messages())
    # Lost at the kill: at most the flush period (0.5 s) and a margin for the loaded machine (0.5 s: the
    # recorder-kill test measures 0.30 to 0.43 s lost at this flush period, test/distributed/test_recorder_kill.py).
    lost_s = (recorder_killed_wall_ns - last_recorded_ns) * 1e-9
    print(f"\nthe killed recorder lost the last {lost_s:.2f} s")
    assert lost_s < 0.5 + 0.5
    second = BagReader(second_recording).scan()
    assert second.complete and second.topics["/parts/states"].message_count > 50
