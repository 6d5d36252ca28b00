"""The link between the hosts cut mid-session while the hand holds the peg, then restored.

Host A (operator) runs the tracker and glove drivers and a session recorder; host B (compute)
runs the constraint manager, the stiffness controller and the physics on
``scenes/peg_in_hole.yaml``, plus a second recorder that sees what B received and did. The
synthetic hand stands at the peg, the glove closes and the hand holds the peg where it stands
for the rest of the session. While the peg is held the link is cut for CUT_S (well inside
Fast DDS's 20 s lease, so the participants stay matched), then restored.

Asserted from the recordings: B releases the peg by the tracker timeout (within MARGIN_S of
``tracker_timeout_s`` after the last hand pose B received), the peg falls and stays finite and in
the scene, no rollback, no node exits; when the link is back, fresh hand poses reach B, fresh part
states reach A, and since the glove never opened the peg is grasped again.

Needs root and iproute2 (skipped with the reason otherwise), like test_two_hosts.py whose
process helpers (``virdas_ros/testing/netns.py``) and ``hosts`` fixture (conftest) it shares.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from virdas_ros.testing.netns import unavailable_reason, wait_for

REASON = unavailable_reason()
pytestmark = pytest.mark.skipif(REASON is not None, reason=REASON or "")

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "scenes" / "peg_in_hole.yaml"
BIN = Path(sys.executable).parent

PEG_START_M = (0.05, 0.0, 0.015)  # the peg's COM where it stands on the ground (scene file)
# The hand holds the peg where it stands, for HOLD_S before the cut. (Not lifted: a dropped peg that
# tips over rolls away gaining speed, a physics artefact seen here after 5 and 10 mm drops on a very
# loaded machine, which would fail this test for a reason that is no part of the link fault.)
HOLD_S = 1.0
# The controller's default is 0.1 s; on this loaded 2-core machine B once went 0.106 s without a pose
# (100 Hz) and released the peg before any cut, so the test runs with 0.25 s, passed explicitly.
TRACKER_TIMEOUT_S = 0.25
# The check timer's period (timeout / 4 = 62.5 ms) plus scheduling: measured 270 to 309 ms from the last pose to
# the release in 7 runs (docs/reliability.md), at most 59 ms past the timeout; 0.15 s.
MARGIN_S = 0.15
CUT_S = 2.5                       # link down this long: far below the 20 s DDS lease
HELD_TOPICS = ["/hand/pose", "/glove/grasp", "/parts/states", "/hand/wrench", "/assembly/events",
               "/assembly/stiffness"]




class Recording:
    """The messages a (possibly still running) recorder has written: (log ns, publish ns, message) per topic."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def read(self, topics: list[str]) -> dict[str, list[tuple[int, int, object]]]:
        from rclpy.serialization import deserialize_message

        from virdas_ros.bag.reader import BagReader
        from virdas_ros.ros.messages import message_type_from_name

        result: dict[str, list[tuple[int, int, object]]] = {topic: [] for topic in topics}
        if not self.path.exists():
            return result
        try:
            for message in BagReader(self.path).messages(topics):
                result[message.topic].append((message.log_time_ns, message.publish_time_ns,
                                              deserialize_message(message.data, message_type_from_name(message.type_name))))
        except Exception:  # noqa: BLE001 - the recorder may be writing its header right now: nothing yet
            return {topic: [] for topic in topics}
        return result


def peg_of(states) -> object:
    return next(part for part in states.parts if part.name == "peg")


def events(recorded, kind: int, source: str = "stiffness_controller") -> list[tuple[int, int, object]]:
    return [(log, pub, e) for log, pub, e in recorded["/assembly/events"] if e.kind == kind and e.source == source]


def stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_a_cut_link_releases_the_held_peg_within_the_tracker_timeout_and_the_session_resumes(hosts, tmp_path) -> None:
    from virdas_msgs.msg import AssemblyEvent

    pair, processes = hosts
    in_a, in_b = Recording(tmp_path / "host_a.mcap"), Recording(tmp_path / "host_b.mcap")
    topics = f"topics:=[{', '.join(repr(t) for t in HELD_TOPICS)}]"

    def recorder(recording: Recording) -> list[str]:
        return [str(BIN / "virdas_session_recorder"), "--ros-args", "-p", f"output:={recording.path}",
                "-p", topics, "-p", "flush_period_s:=0.2"]

    started: dict[str, subprocess.Popen] = {}

    def start(namespace: str, name: str, command: list[str]) -> None:
        with open(tmp_path / f"{name}.log", "w") as log:  # the child keeps its own descriptor
            started[name] = processes.start(pair.command(namespace, command), stdout=log, stderr=subprocess.STDOUT)

    def logs() -> str:
        return "\n".join(f"--- {name} (exit {process.poll()}):\n{(tmp_path / f'{name}.log').read_text()[-1500:]}"
                         for name, process in started.items())

    # B first, with its own recorder; A's recorder hearing B's part states means A and B found each other.
    start(pair.b, "recorder_b", recorder(in_b))
    start(pair.b, "constraint_manager", [str(BIN / "virdas_constraint_manager"), "--ros-args", "-p", f"scene:={SCENE}"])
    start(pair.b, "stiffness_controller", [
        str(BIN / "virdas_stiffness_controller"), "--ros-args", "-p", f"scene:={SCENE}",
        "-p", f"experience_table:={tmp_path / 'table.json'}", "-p", f"tracker_timeout_s:={TRACKER_TIMEOUT_S}"])
    # The scene's 1 ms step: at 2 ms the dropped peg tips over, and a peg on its side rolls away
    # gaining speed (a PyBullet artefact that is no part of this fault).
    start(pair.b, "physics", [str(BIN / "virdas_physics"), "--ros-args", "-p", f"scene:={SCENE}",
                              "-p", "publish_rate_hz:=50.0"])
    start(pair.a, "recorder_a", recorder(in_a))
    assert wait_for(lambda: len(in_a.read(["/parts/states"])["/parts/states"]) >= 5, 40.0, poll_s=0.25), \
        f"no part states from B reached A's recorder\n{logs()}"

    # The glove closes first and stays closed for the whole session; once B hears it, the tracker
    # starts with the hand at the peg's centre of mass, where it stays: B grasps the peg at its first
    # hand pose.
    x, y, z = PEG_START_M
    start(pair.a, "glove_driver", [
        str(BIN / "virdas_glove_driver"), "--ros-args", "-p", "source:=synthetic", "-p", "grasp_time_s:=0.2",
        "-p", "release_time_s:=599.0", "-p", "duration_s:=600.0", "-p", "rate_hz:=50.0"])
    assert wait_for(lambda: any(g.grasping for _, _, g in in_b.read(["/glove/grasp"])["/glove/grasp"]), 30.0,
                    poll_s=0.25), f"B did not hear the closed glove\n{logs()}"
    start(pair.a, "tracker_driver", [
        str(BIN / "virdas_tracker_driver"), "--ros-args", "-p", "source:=synthetic", "-p", "motion:=approach_insert",
        "-p", f"start_m:=[{x}, {y}, {z}]", "-p", f"end_m:=[{x}, {y}, {z}]", "-p", "move_start_s:=3.0",
        "-p", "move_duration_s:=1.5", "-p", "duration_s:=600.0", "-p", "rate_hz:=100.0"])

    def held_for_a_while() -> bool:
        # (and B's recorder hears the hand poses, which the release delay is measured from)
        recorded = in_b.read(["/parts/states", "/assembly/events", "/hand/pose"])
        grasped, states = events(recorded, AssemblyEvent.KIND_GRASPED), recorded["/parts/states"]
        return (bool(grasped) and bool(states) and peg_of(states[-1][2]).grasped
                and states[-1][0] > grasped[0][0] + HOLD_S * 1e9
                and any(log > grasped[0][0] for log, _, _ in recorded["/hand/pose"]))

    def progress() -> str:
        recorded = in_b.read(["/parts/states", "/assembly/events"])
        peg = peg_of(recorded["/parts/states"][-1][2]) if recorded["/parts/states"] else None
        return (f"B's events: {[e.message for _, _, e in recorded['/assembly/events']]}; last peg state: "
                f"{(peg.com.x, peg.com.y, peg.com.z, peg.grasped) if peg else None}\n{logs()}")

    assert wait_for(held_for_a_while, 30.0, poll_s=0.25), f"the peg was not grasped and held: {progress()}"
    for name, process in started.items():
        assert process.poll() is None, f"{name} exited before the cut\n{logs()}"

    # -- the cut --------------------------------------------------------------------------
    pair.set_link(False)
    assert not pair.link_is_up()
    cut_ns, cut_s = time.time_ns(), time.monotonic()

    def released_in_b() -> bool:
        return any(log > cut_ns for log, _, _ in events(in_b.read(["/assembly/events"]), AssemblyEvent.KIND_UNGRASPED))

    assert wait_for(released_in_b, 10.0, poll_s=0.1), f"B did not release the peg after the cut\n{logs()}"
    # Keep the link down for CUT_S in all (the fault's length), watching that nothing exits meanwhile.
    assert not wait_for(lambda: any(p.poll() is not None for p in started.values()), CUT_S - (time.monotonic() - cut_s),
                        poll_s=0.1), f"a node exited while the link was down\n{logs()}"

    # -- the link returns -----------------------------------------------------------------
    restore_ns = time.time_ns()  # before the call: the link is still down at this moment
    pair.set_link(True)
    assert pair.link_is_up()

    def resumed() -> bool:
        b = in_b.read(["/hand/pose", "/assembly/events"])
        a = in_a.read(["/parts/states", "/assembly/events"])
        return (any(pub > restore_ns for _, pub, _ in b["/hand/pose"])
                and any(pub > restore_ns for _, pub, _ in a["/parts/states"])
                and any(log > restore_ns for log, _, _ in events(a, AssemblyEvent.KIND_GRASPED)))

    def resumption() -> str:
        b = in_b.read(["/hand/pose", "/assembly/events"])
        a = in_a.read(["/parts/states", "/assembly/events"])
        return (f"fresh hand poses in B: {sum(pub > restore_ns for _, pub, _ in b['/hand/pose'])}, fresh part states "
                f"in A: {sum(pub > restore_ns for _, pub, _ in a['/parts/states'])}; B's events after the restore: "
                f"{[e.message for log, _, e in b['/assembly/events'] if log > restore_ns]}; A's: "
                f"{[e.message for log, _, e in a['/assembly/events'] if log > restore_ns]}\n{logs()}")

    assert wait_for(resumed, 30.0, poll_s=0.25), f"the session did not resume after the link came back: {resumption()}"
    # Held again: the physics reports the peg grasped in a fresh part state that reached A.
    assert wait_for(lambda: any(pub > restore_ns and peg_of(s).grasped
                                for _, pub, s in in_a.read(["/parts/states"])["/parts/states"]), 10.0, poll_s=0.25), \
        f"no fresh part state with the peg grasped reached A\n{logs()}"
    for name, process in started.items():
        assert process.poll() is None, f"{name} exited\n{logs()}"
    for name in ("recorder_a", "recorder_b"):
        assert processes.stop(started[name]) == 0, logs()
    a, b = in_a.read(HELD_TOPICS), in_b.read(HELD_TOPICS)

    # -- B released the peg by the tracker timeout, soon enough -----------------------------
    poses_b = [log for log, _, _ in b["/hand/pose"]]
    last_pose_ns = max(t for t in poses_b if t < restore_ns)
    assert last_pose_ns <= cut_ns + 50_000_000  # at most what was in flight at the cut
    grasped_b = events(b, AssemblyEvent.KIND_GRASPED)
    released_b = events(b, AssemblyEvent.KIND_UNGRASPED)
    first_grasp_ns = grasped_b[0][0]
    assert first_grasp_ns < cut_ns and not [e for log, _, e in released_b if first_grasp_ns < log < cut_ns], \
        "the peg was released before the cut"  # held from the grasp until the cut
    cut_release = [e for log, _, e in released_b if cut_ns < log < restore_ns]
    assert len(cut_release) == 1, [e.message for _, _, e in released_b]
    release = cut_release[0]
    assert "tracker has been silent" in release.message and list(release.parts) == ["peg"]
    silent_s = float(re.search(r"silent for ([0-9.]+) s", release.message).group(1))
    delay_s = (stamp_ns(release.header.stamp) - last_pose_ns) * 1e-9  # B's clock; one machine, one clock
    print(f"\nrelease {delay_s * 1e3:.1f} ms after the last hand pose B received (controller: silent {silent_s:.3f} s, "
          f"timeout {TRACKER_TIMEOUT_S} s); cut {CUT_S} s")
    assert TRACKER_TIMEOUT_S <= silent_s <= TRACKER_TIMEOUT_S + MARGIN_S  # (the message rounds to 1 ms)
    assert TRACKER_TIMEOUT_S - 0.02 <= delay_s <= TRACKER_TIMEOUT_S + MARGIN_S  # 0.02: one pose may miss one reader
    # At once a zero wrench, and nothing else while the link was down (no stale force).
    cut_wrenches = [w for log, _, w in b["/hand/wrench"] if cut_ns + 50_000_000 < log < restore_ns]
    assert cut_wrenches and all(w.part == "" and [w.wrench.force.x, w.wrench.force.y, w.wrench.force.z]
                                == pytest.approx([0.0, 0.0, 0.0], abs=1e-12) for w in cut_wrenches)
    # A heard nothing from B while the link was down, and the release only once it was back.
    assert not [log for log, _, _ in a["/parts/states"] if cut_ns + 50_000_000 < log < restore_ns]
    released_a = [(log, e) for log, _, e in events(a, AssemblyEvent.KIND_UNGRASPED) if e.header.stamp == release.header.stamp]
    assert len(released_a) == 1 and released_a[0][0] > restore_ns

    # -- nothing exploded -----------------------------------------------------------------
    for host, recorded in (("A", a), ("B", b)):
        assert not [e.message for _, _, e in recorded["/assembly/events"] if e.kind == AssemblyEvent.KIND_ROLLBACK], host
        for _, _, states in recorded["/parts/states"]:
            peg = peg_of(states)
            position = (peg.com.x, peg.com.y, peg.com.z)
            assert all(math.isfinite(v) for v in position), (host, position)
            # the scene: a 60 mm block at the origin, the peg 50 mm beside it on the ground
            assert abs(peg.com.x - x) < 0.05 and abs(peg.com.y - y) < 0.05 and -0.001 < peg.com.z < z + 0.02, \
                (host, position)
    # Every events publisher was heard (no QoS mismatch), so no ROLLBACK above means none; the
    # physics's own log says the same.
    for name in ("recorder_a", "recorder_b"):
        recorder_log = (tmp_path / f"{name}.log").read_text()
        assert "subscribed to /assembly/events" in recorder_log and "incompatible QoS" not in recorder_log, logs()
    physics_log = (tmp_path / "physics.log").read_text()
    assert "scene 'peg_in_hole'" in physics_log and "rolled back" not in physics_log  # (the log is there)
    # Released, it stands where it was held when the link returns.
    peg_before_restore = peg_of([s for log, _, s in b["/parts/states"] if log < restore_ns][-1])
    rest = (peg_before_restore.com.x - x, peg_before_restore.com.y - y, peg_before_restore.com.z - z)
    assert not peg_before_restore.grasped and all(abs(d) < 0.002 for d in rest), peg_before_restore.com

    # -- the session resumed --------------------------------------------------------------
    assert any(pub > restore_ns for _, pub, _ in b["/hand/pose"])         # hand poses reach B again
    assert any(pub > restore_ns for _, pub, _ in a["/parts/states"])      # B's part states reach A again
    # Grasped again (more grasps may follow: on a loaded machine B can go tracker_timeout_s without a
    # pose after the restore too, and each such release is followed by a re-grasp)
    regrasp_b = [e for log, _, e in grasped_b if log > restore_ns]
    assert regrasp_b and list(regrasp_b[0].parts) == ["peg"], [e.message for _, _, e in grasped_b]
    regrasp_a = [e for log, _, e in events(a, AssemblyEvent.KIND_GRASPED) if log > restore_ns]
    assert regrasp_a and regrasp_a[0].header.stamp == regrasp_b[0].header.stamp
    assert a["/glove/grasp"] and all(g.grasping for log, _, g in a["/glove/grasp"] if log > first_grasp_ns)  # closed throughout
    assert [log for log, _, _ in grasped_b if log < restore_ns] == [first_grasp_ns]  # one grasp until the cut
    # The spring pulls again: wrenches on the peg from B after the re-grasp, and they reached A.
    assert any(w.part == "peg" and w.wrench.force.z != 0.0 for log, _, w in a["/hand/wrench"] if log > restore_ns)

    # Figures for the reliability notes (printed with -s).
    fresh_pose_b = min(log for log, pub, _ in b["/hand/pose"] if pub > restore_ns)
    fresh_state_a = min(log for log, pub, _ in a["/parts/states"] if pub > restore_ns)
    regrasp_ns = min(log for log, _, _ in grasped_b if log > restore_ns)
    cut_poses = [pub for _, pub, _ in b["/hand/pose"] if cut_ns < pub < restore_ns]
    print(f"after the restore: first fresh hand pose in B {(fresh_pose_b - restore_ns) * 1e-6:.0f} ms, first fresh "
          f"part state in A {(fresh_state_a - restore_ns) * 1e-6:.0f} ms, re-grasp {(regrasp_ns - restore_ns) * 1e-6:.0f} ms; "
          f"{len(cut_poses)} hand poses published during the cut reached B afterwards; peg at rest "
          f"{max(abs(d) for d in rest) * 1e3:.2f} mm from where it stood; "
          f"{len([1 for log, _, _ in released_b if log > restore_ns])} load-induced releases after the restore")
