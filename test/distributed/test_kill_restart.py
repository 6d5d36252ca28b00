"""Every node of a running session killed with SIGKILL and restarted in turn: the session goes on.

One process per node (``virdas_ros.session.launch.ProcessGraph``), as on a real set-up. The test plays the
devices itself, live: an in-process node publishes the tracker's poses and the glove's joint
angles on the device topics (``/mocap/hand/pose``, ``/glove/raw_joint_states``) at 100 Hz, and the
tracker and glove drivers relay them, so they can be killed like any other node. The hand stays
where it is until the test moves it on, so a restart may take as long as the machine needs: the
physics is killed with the peg held up in the air (it must resume with the peg in the air, from
its checkpoint, not back on the table), the other nodes with the peg seated in the hole. Each
kill is followed by its node's own recovery check; at the end the peg must be assembled as in an
undisturbed session, and every process must stop cleanly.

The same in-process node watches the topics; every wait is a spin until a condition or a deadline.
"""

from __future__ import annotations

import bisect
import re
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import JointState

from virdas_msgs.msg import AssemblyEvent, GraspState, HandWrench, JointSpecArray, PartStateArray
from virdas_ros.bag.reader import BagReader
from virdas_ros.core.grasp import DEFAULT_JOINT_NAMES, SyntheticGlove
from virdas_ros.session.launch import ProcessGraph
from virdas_ros.physics.checkpoint import CheckpointError, read_checkpoint, scene_digest
from virdas_ros.ros.subscriptions import take_waiting
from virdas_ros.ros.topics import (
    ASSEMBLY_EVENTS, EVENT_QOS, GLOVE_GRASP, HAND_POSE, HAND_WRENCH, JOINT_SPECS, LATCHED_QOS, PART_STATES, RELAY_QOS,
    STREAM_QOS,
)

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = str(REPOSITORY / "scenes" / "peg_in_hole.yaml")
SEATED_PEG_POSITION_M = np.array([0.0, 0.0, 0.025])
RESTING_PEG_Z_M = 0.015  # where the scene puts the peg, and where a physics restarted from the scene would
DEVICE_POSE_TOPIC = "/mocap/hand/pose"
DEVICE_GLOVE_TOPIC = "/glove/raw_joint_states"
# A restart on a loaded 2-core machine: Python, rclpy, PyBullet, numba's cached kernel, discovery. Measured
# beside the running graph (load average 8 to 14 from other jobs): the restarted physics published its
# first state 9 s to 25 s after the kill (wait() prints each wait). The hand waits for the restart, so
# this is only the deadline of a node that does not come back.
RECOVERY_DEADLINE_S = 90.0


BESIDE_M, UP_M = (0.05, 0.0, 0.015), (0.05, 0.0, 0.055)
OVER_M, SEATED_HAND_M = (0.0, 0.0, 0.055), (0.0, 0.0, 0.022)


class Devices:
    """The tracker and the glove, played live at ``rate_hz`` from their own thread (as devices are: a
    test executor busy with six streams must not make the tracker fall silent): the hand holds still
    where it is until :meth:`move_to` moves it on (a smoothstep from where it is), the glove is open
    or closed."""

    def __init__(self, node, start_m, rate_hz: float = 100.0) -> None:
        self.node = node
        self.pose_publisher = node.create_publisher(PoseStamped, DEVICE_POSE_TOPIC, RELAY_QOS)
        self.glove_publisher = node.create_publisher(JointState, DEVICE_GLOVE_TOPIC, RELAY_QOS)
        self.glove = SyntheticGlove()
        self.closed = False
        self._lock = threading.Lock()
        self._from_m = self._to_m = np.array(start_m, dtype=float)
        self._move_start_s, self._move_s = time.monotonic(), 1e-9
        self._period_s = 1.0 / rate_hz
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="devices", daemon=True)
        self._thread.start()

    def position_m(self, now_s: float) -> np.ndarray:
        with self._lock:
            fraction = min(1.0, max(0.0, (now_s - self._move_start_s) / self._move_s))
            return self._from_m + (3.0 * fraction**2 - 2.0 * fraction**3) * (self._to_m - self._from_m)

    def move_to(self, target_m, duration_s: float) -> None:
        now_s = time.monotonic()
        start_m = self.position_m(now_s)
        with self._lock:
            self._from_m, self._to_m = start_m, np.array(target_m, dtype=float)
            self._move_start_s, self._move_s = now_s, duration_s

    def arrived(self) -> bool:
        with self._lock:
            return time.monotonic() >= self._move_start_s + self._move_s

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        next_s = time.monotonic()
        while not self._stop.is_set():
            self._publish()
            next_s = max(next_s + self._period_s, time.monotonic())  # a late sample is not caught up
            self._stop.wait(next_s - time.monotonic())  # the devices' own rate

    def _publish(self) -> None:
        stamp = self.node.get_clock().now().to_msg()
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, "world"
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = (float(v) for v in self.position_m(time.monotonic()))
        pose.pose.orientation.w = 1.0
        self.pose_publisher.publish(pose)
        glove = JointState(name=list(DEFAULT_JOINT_NAMES))
        glove.header.stamp = stamp
        glove.position = [self.glove.closed_rad if self.closed else self.glove.open_rad] * len(DEFAULT_JOINT_NAMES)
        self.glove_publisher.publish(glove)


JOINT_CHANGE = re.compile(r"^\[\w+\] \[(?P<stamp>[0-9.]+)\] \[physics\]: joints added \[(?P<added>[^]]*)\], "
                          r"changed \[(?P<changed>[^]]*)\]", re.MULTILINE)
REVOLUTE_FORMED = re.compile(r"^\[\w+\] \[(?P<stamp>[0-9.]+)\] \[constraint_manager\]: joint_(formed|changed): "
                             r"block -> peg: revolute", re.MULTILINE)


LOG_LINE = re.compile(r"^\[\w+\] \[(?P<stamp>[0-9.]+)\] (?P<line>.*)$", re.MULTILINE)


def logged_at(log_path: Path, text: str) -> list[float]:
    """Wall times [s] of the log lines of ``log_path`` that contain ``text``."""
    return [float(m["stamp"]) for m in LOG_LINE.finditer(log_path.read_text()) if text in m["line"]]


def physics_took_revolute(physics_log: str, manager_log: str) -> bool:
    """The physics set up or changed the peg's joint after the manager made it revolute (both logs
    stamp on the same wall clock; the latched spec may reach the physics as its first, or as a change)."""
    revolute = [float(m["stamp"]) for m in REVOLUTE_FORMED.finditer(manager_log)]
    taken = [float(m["stamp"]) for m in JOINT_CHANGE.finditer(physics_log) if "block__peg" in m["added"] + m["changed"]]
    return bool(revolute and taken and max(taken) >= revolute[-1])


@dataclass
class Heard:
    """A message and when the observer took it: ``at_s`` on time.monotonic, ``wall_s`` on time.time
    (the clock the nodes' logs and the drivers' stamps are on)."""

    at_s: float
    wall_s: float
    message: object


class Observer:
    """Subscribes to the session's topics and keeps what it hears, with receive times."""

    def __init__(self, graph) -> None:
        self.graph = graph
        self.node = graph.create_node("kill_restart_observer")
        self.heard: dict[str, list[Heard]] = {}
        self._subscriptions: dict[str, object] = {}
        for topic, message_type, qos in ((PART_STATES, PartStateArray, STREAM_QOS), (HAND_POSE, PoseStamped, STREAM_QOS),
                                         (HAND_WRENCH, HandWrench, STREAM_QOS), (GLOVE_GRASP, GraspState, STREAM_QOS),
                                         (JOINT_SPECS, JointSpecArray, LATCHED_QOS),
                                         (ASSEMBLY_EVENTS, AssemblyEvent, EVENT_QOS)):
            self.heard[topic] = []
            self._subscriptions[topic] = self.node.create_subscription(message_type, topic, self._keeper(topic), qos)

    def _keeper(self, topic: str):
        # Everything waiting is taken at once: at one message per wake-up an observer falls seconds
        # behind six streams on a loaded machine, and its "last part state" is then an old one.
        def keep(message) -> None:
            now_s, wall_s = time.monotonic(), time.time()
            self.heard[topic].append(Heard(now_s, wall_s, message))
            self.heard[topic].extend(Heard(now_s, wall_s, waiting) for waiting in take_waiting(self._subscriptions[topic]))
        return keep

    def since(self, topic: str, at_s: float) -> list:
        # Conditions call this after every callback: a scan of everything heard (tens of thousands
        # of part states) made the observer itself the slow part of the graph.
        heard = self.heard[topic]
        return [h.message for h in heard[bisect.bisect_right(heard, at_s, key=lambda h: h.at_s):]]

    def taken_after_wall(self, topic: str, wall_s: float) -> list:
        """Messages taken after ``wall_s`` (time.time), e.g. after a log line of the node that sent them."""
        heard = self.heard[topic]
        return [h.message for h in heard[bisect.bisect_right(heard, wall_s, key=lambda h: h.wall_s):]]

    def stamped_after(self, topic: str, wall_s: float) -> list:
        """Messages stamped at or after ``wall_s`` (for topics stamped on the wall clock: the drivers' samples,
        the controller's wrenches and events, which carry the hand pose's stamp): a message the observer
        takes late is still judged by when it was sent."""
        return [h.message for h in self.heard[topic]
                if h.message.header.stamp.sec + 1e-9 * h.message.header.stamp.nanosec >= wall_s]

    def peg(self, states: PartStateArray):
        return next(p for p in states.parts if p.name == "peg")

    def last_peg(self):
        return self.peg(self.heard[PART_STATES][-1].message) if self.heard[PART_STATES] else None

    def events(self, kind: int, stamped_after_wall_s: float = 0.0) -> list[AssemblyEvent]:
        """Events of ``kind`` stamped at or after a wall time (the controller's events carry hand-pose stamps)."""
        return [e for e in self.stamped_after(ASSEMBLY_EVENTS, stamped_after_wall_s) if e.kind == kind]

    def wait(self, condition, what: str, timeout_s: float = RECOVERY_DEADLINE_S) -> None:
        started_s = time.monotonic()
        assert self.graph.spin_until(condition, timeout_s), f"{what} (waited {timeout_s:g} s)"
        # The margins above come from these figures (printed with -s).
        print(f"\n{time.monotonic() - started_s:6.2f} s until not: {what}", end="")


def test_each_node_killed_and_restarted_in_turn_and_the_session_goes_on(ros_graph, tmp_path):
    first_recording, second_recording = tmp_path / "session.mcap", tmp_path / "session.after_kill.mcap"
    graph = ProcessGraph({
        "session_recorder": {"output": str(first_recording), "all": True},
        "constraint_manager": {"scene": SCENE},
        # A tracker silent for 1 s is a dead one. The default quarter second is too short here: the devices
        # are a thread of this test, which shares its CPU with the observer of six streams and with each
        # restarted node's start-up, and a pause of 0.26 s of that thread made the controller let go and
        # grasp again mid-move, the peg then held 13 mm off the hand (tracker dropouts at the default are
        # tested in test/e2e/test_session_faults.py).
        "stiffness_controller": {"scene": SCENE, "experience_table": str(tmp_path / "experience.json"),
                                 "tracker_timeout_s": 1.0},
        "physics": {"scene": SCENE},
        "tracker_driver": {"source": "relay", "input_topic": DEVICE_POSE_TOPIC},
        "glove_driver": {"source": "relay", "input_topic": DEVICE_GLOVE_TOPIC},
    }, tmp_path / "logs", env=ros_graph.env())
    observer = Observer(ros_graph)
    devices = Devices(observer.node, BESIDE_M)

    def logs() -> str:
        return "\n".join(f"--- {p.name}\n{p.log_excerpt(1500)}" for p in graph.processes)

    graph.start()
    try:
        # The hand closes once the graph is up: part states flow, the drivers listen on the device topics.
        observer.wait(lambda: observer.heard[PART_STATES] and observer.node.count_subscribers(DEVICE_POSE_TOPIC) > 0
                      and observer.node.count_subscribers(DEVICE_GLOVE_TOPIC) > 0
                      and observer.node.count_publishers(HAND_WRENCH) > 0, "the graph did not come up", 60.0)
        devices.closed = True
        observer.wait(lambda: observer.events(AssemblyEvent.KIND_GRASPED), "no grasp of the peg")
        assert observer.events(AssemblyEvent.KIND_GRASPED)[-1].parts == ["peg"]
        devices.move_to(UP_M, 1.0)

        # 1. Physics, with the peg held up in the air.
        # Killed once the peg hangs still in the hand and the checkpoint holds it there: the checkpoint
        # is written every 0.1 s of the physics' wall time, and a physics starved of CPU writes it later.
        checkpoint_path, scene_sha256 = tmp_path / "logs" / "physics.checkpoint.json", scene_digest(SCENE)

        def checkpointed_peg_m() -> np.ndarray | None:
            try:
                checkpoint = read_checkpoint(checkpoint_path, scene_sha256)
            except CheckpointError:  # not written yet
                return None
            return checkpoint.state.positions_m[checkpoint.state.names.index("peg")]

        def lifted_and_still() -> bool:
            peg = observer.last_peg()
            if not (peg is not None and peg.grasped and peg.pose.position.z > 0.045
                    and np.linalg.norm([peg.twist.linear.x, peg.twist.linear.y, peg.twist.linear.z]) < 0.02):
                return False
            checkpointed_m = checkpointed_peg_m()
            return checkpointed_m is not None and np.linalg.norm(checkpointed_m - [peg.com.x, peg.com.y, peg.com.z]) < 0.002
        observer.wait(lifted_and_still, f"the peg was not lifted and still: {observer.last_peg()}")
        before = observer.last_peg()
        assert graph.kill("physics") == -9
        # What the restart resumes from: the last checkpoint (every 0.1 s) of the killed process.
        checkpoint_com_m = checkpointed_peg_m()
        before_com_m = np.array([before.com.x, before.com.y, before.com.z])
        assert np.linalg.norm(checkpoint_com_m - before_com_m) < 0.005, (checkpoint_com_m, before_com_m)
        graph.restart("physics")
        physics_log = graph.node("physics").log_path
        observer.wait(lambda: logged_at(physics_log, "resumed from checkpoint"), "the restarted physics did not resume")
        resumed_wall_s = logged_at(physics_log, "resumed from checkpoint")[0]
        observer.wait(lambda: observer.taken_after_wall(PART_STATES, resumed_wall_s), "the restarted physics publishes no states")
        after = observer.peg(observer.taken_after_wall(PART_STATES, resumed_wall_s)[0])
        # From its checkpoint, not from the scene: the peg is still up in the air. (Not compared
        # more closely: the first state this observer hears may come a second after the resume,
        # and the peg hangs on the soft, delay-clamped spring with the velocity it had.)
        assert after.pose.position.z > RESTING_PEG_Z_M + 0.02, (before.pose.position, after.pose.position)

        # Then the peg is carried over the hole, inserted and seated, with the revolute joint.
        devices.move_to(OVER_M, 1.5)
        observer.wait(devices.arrived, "the hand did not arrive over the hole")
        # The peg follows before the hand goes down: a physics that the machine's load keeps behind real time
        # lets it trail the hand, and a hand that went on would push it down beside the hole.
        def over_the_hole() -> bool:
            peg = observer.last_peg()
            return peg is not None and peg.grasped and np.linalg.norm([peg.com.x - OVER_M[0], peg.com.y - OVER_M[1],
                                                                      peg.com.z - OVER_M[2]]) < 0.005
        observer.wait(over_the_hole, f"the peg did not follow the hand over the hole: {observer.last_peg()}")
        devices.move_to(SEATED_HAND_M, 2.0)
        # Seated in the graph, not only in the manager: the physics has realized the revolute joint
        # (its log says it took the insert's joint after the manager made it revolute). Killed before
        # that, the manager can take the joint spec with it (on a loaded machine the physics once
        # never got it, and the peg, still on a sliding joint, floated up off its seat).
        def seated() -> bool:
            peg = observer.last_peg()
            specs = observer.heard[JOINT_SPECS]
            return (peg is not None and peg.grasped and specs and any(j.type == "revolute" for j in specs[-1].message.joints)
                    and np.linalg.norm([peg.pose.position.x, peg.pose.position.y, peg.pose.position.z - 0.025]) < 1.5e-3
                    and physics_took_revolute(graph.node("physics").log_path.read_text(),
                                              graph.node("constraint_manager").log_path.read_text()))
        observer.wait(seated, f"the peg was not seated and held: {observer.last_peg()}")
        joints_before = {(j.name, j.type, j.parent, j.child) for j in observer.heard[JOINT_SPECS][-1].message.joints}

        # 2. The constraint manager: the new one re-captures from live part states and publishes the same joints.
        graph.kill("constraint_manager")
        graph.restart("constraint_manager")
        manager_log = graph.node("constraint_manager").log_path  # both managers' output, one after the other
        observer.wait(lambda: len(logged_at(manager_log, "serving")) == 2, "the manager did not restart")
        restarted_wall_s = logged_at(manager_log, "serving")[1]
        observer.wait(lambda: observer.taken_after_wall(JOINT_SPECS, restarted_wall_s),
                      "the restarted manager published no joint specs")
        observer.wait(lambda: {(j.name, j.type, j.parent, j.child)
                               for j in observer.taken_after_wall(JOINT_SPECS, restarted_wall_s)[-1].joints}
                      == joints_before, f"joints after the restart differ from {joints_before}")

        # 3. The stiffness controller: the new one grasps the peg again (the glove is still closed).
        killed_wall_s = time.time()
        graph.kill("stiffness_controller")
        graph.restart("stiffness_controller")
        observer.wait(lambda: observer.events(AssemblyEvent.KIND_GRASPED, killed_wall_s), "no grasp after the restart")
        assert observer.events(AssemblyEvent.KIND_GRASPED, killed_wall_s)[-1].parts == ["peg"]
        observer.wait(lambda: any(w.part == "peg" for w in observer.stamped_after(HAND_WRENCH, killed_wall_s)),
                      "no wrench on the peg after the restart")

        # 4. The tracker driver: the controller lets go while it is silent, and grasps again when poses return.
        killed_wall_s = time.time()
        graph.kill("tracker_driver")
        observer.wait(lambda: observer.events(AssemblyEvent.KIND_UNGRASPED, killed_wall_s),
                      "no release while the tracker is dead")
        assert "silent" in observer.events(AssemblyEvent.KIND_UNGRASPED, killed_wall_s)[0].message
        restarted_wall_s = time.time()
        graph.restart("tracker_driver")
        observer.wait(lambda: observer.stamped_after(HAND_POSE, restarted_wall_s)
                      and observer.events(AssemblyEvent.KIND_GRASPED, restarted_wall_s),
                      "no hand poses or no grasp after the tracker's restart")

        # 5. The glove driver: the grasp holds through its outage (no glove message is no release).
        killed_wall_s = time.time()
        graph.kill("glove_driver")
        graph.restart("glove_driver")
        observer.wait(lambda: observer.stamped_after(GLOVE_GRASP, killed_wall_s),
                      "the restarted glove driver publishes no grasp state")
        assert observer.stamped_after(GLOVE_GRASP, killed_wall_s)[0].grasping
        assert not [e.message for e in observer.events(AssemblyEvent.KIND_UNGRASPED, killed_wall_s) if "glove" in e.message]

        # 6. The recorder: the killed file is readable to its last flush; the new one records the rest.
        recorder_killed_wall_ns = time.time_ns()
        graph.kill("session_recorder")
        graph.restart("session_recorder", output=str(second_recording))
        observer.wait(lambda: second_recording.exists(), "the restarted recorder opened no file")
        recorder_log = graph.node("session_recorder").log_path  # both recorders' output, one after the other
        observer.wait(lambda: recorder_log.read_text().count(f"subscribed to {PART_STATES} ") == 2,
                      "the restarted recorder does not record the part states")
        subscribed_at = time.monotonic()
        observer.wait(lambda: len(observer.since(PART_STATES, subscribed_at)) >= 100,
                      "no part states after the recorder's restart")  # what the new file must hold
        running = graph.poll()
        assert all(code is None for code in running.values()), running

        # The hand opens; the peg stays seated.
        devices.closed = False
        observer.wait(lambda: any("glove opened" in e.message for e in observer.events(AssemblyEvent.KIND_UNGRASPED)),
                      "no release at the end")
        ros_graph.spin_for(1.0)  # the peg settles after the release: the assertion below is on where it rests
    except AssertionError:
        print(f"\n{logs()}")  # shown with the failure: what each node said
        raise
    finally:
        devices.stop()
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
