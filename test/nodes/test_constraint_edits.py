"""Relations edited at runtime through the constraint manager's service, in-process and through `virdas constraint`.

The manager serves scenes/hinge_slider.yaml; every request goes through /assembly/edit_constraint,
every outcome comes back on the reply, on /assembly/constraint_requests (which a session
recorder records) and, when refused, as a reason event; a refused request changes nothing.
"""

import math
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.parameter import Parameter

from virdas_msgs.msg import AssemblyEvent, ConstraintRequest, JointSpecArray
from virdas_msgs.srv import EditConstraint
from virdas_ros.nodes.constraint_manager import ConstraintManagerNode
from virdas_ros.nodes.session_recorder import SessionRecorder
from virdas_ros.ros import topics

SCENE = Path(__file__).resolve().parents[2] / "scenes" / "hinge_slider.yaml"


def start_manager(ros_graph):
    overrides = [Parameter("scene", value=str(SCENE)), Parameter("capture_distance_m", value=0.001)]
    return ros_graph.add_node(ConstraintManagerNode(context=ros_graph.context, parameter_overrides=overrides))


class Client:
    """A test node: calls the service and collects joint specs, events and recorded requests."""

    def __init__(self, ros_graph):
        self.ros_graph = ros_graph
        self.node = ros_graph.create_node("edit_client")
        self.client = self.node.create_client(EditConstraint, topics.EDIT_CONSTRAINT)
        self.specs: list[JointSpecArray] = []
        self.events: list[AssemblyEvent] = []
        self.requests: list[ConstraintRequest] = []
        self.node.create_subscription(JointSpecArray, topics.JOINT_SPECS, self.specs.append, topics.LATCHED_QOS)
        self.node.create_subscription(AssemblyEvent, topics.ASSEMBLY_EVENTS, self.events.append, topics.EVENT_QOS)
        self.node.create_subscription(ConstraintRequest, topics.CONSTRAINT_REQUESTS, self.requests.append, topics.EVENT_QOS)
        assert ros_graph.spin_until(self.client.service_is_ready, 10)
        assert ros_graph.spin_until(lambda: self.specs, 10)

    def call(self, operation, name="", **fields):
        request = EditConstraint.Request(operation=operation)
        request.constraint.name = name
        for key in ("rotation_range_rad", "translation_range_m"):
            if key in fields:
                setattr(request, key, list(fields.pop(key)))
        for key, value in fields.items():
            setattr(request.constraint, key, value)
        future = self.client.call_async(request)
        assert self.ros_graph.spin_until(future.done, 10)
        return future.result()

    def joints(self):
        return {j.name: j for j in self.specs[-1].joints}


def state(response):
    """What a refused request must leave as it was: relations, weak flags, captured set, joints and ranges."""
    return ([(c.name, c.type, c.feature_a, c.feature_b, c.weak) for c in response.constraints], list(response.active),
            [(j.name, j.type, j.dof, list(j.constraints), list(j.weak_constraints), j.rotation_lower_rad,
              j.rotation_upper_rad, j.translation_lower_m, j.translation_upper_m) for j in response.joints])


@pytest.fixture
def client(ros_graph):
    start_manager(ros_graph)
    return Client(ros_graph)


def test_the_published_specs_carry_the_scenes_joint_ranges(client):
    joints = client.joints()
    assert joints["post__door"].type == "revolute"
    assert joints["post__door"].rotation_lower_rad == pytest.approx(-1.5708, abs=1e-4)
    assert joints["post__door"].rotation_upper_rad == pytest.approx(1.5708, abs=1e-4)
    assert math.isinf(joints["post__door"].translation_lower_m)
    assert joints["rail__slider"].translation_lower_m == pytest.approx(-0.05, abs=1e-9)
    assert joints["rail__slider"].translation_upper_m == pytest.approx(0.05, abs=1e-9)


def test_list_weak_strong_remove_add_through_the_service(client, ros_graph):
    listing = client.call("list")
    assert listing.accepted
    assert sorted(c.name for c in listing.constraints) == ["door_on_pin", "door_on_shoulder", "slider_guided", "slider_on_rail"]
    pin = next(c for c in listing.constraints if c.name == "door_on_pin")
    assert ((pin.part_a, pin.feature_a, pin.feature_a_kind, pin.part_b, pin.feature_b)
            == ("post", "post_axis", "axis", "door", "door_pin"))
    assert sorted(listing.active) == sorted(c.name for c in listing.constraints)

    published = len(client.specs)
    weak = client.call("weak", "door_on_shoulder")
    assert weak.accepted and weak.reason == "relation 'door_on_shoulder' marked weak"
    assert ros_graph.spin_until(lambda: len(client.specs) > published, 10)
    door = client.joints()["post__door"]
    assert ((door.type, list(door.constraints), list(door.weak_constraints))
            == ("cylindrical", ["door_on_pin"], ["door_on_shoulder"]))
    assert door.rotation_upper_rad == pytest.approx(1.5708, abs=1e-4)  # the hinge's range stays
    assert ros_graph.spin_until(lambda: any(e.kind == AssemblyEvent.KIND_JOINT_CHANGED for e in client.events), 10)

    published = len(client.specs)
    assert client.call("strong", "door_on_shoulder").accepted
    assert ros_graph.spin_until(lambda: len(client.specs) > published, 10)
    assert client.joints()["post__door"].type == "revolute"

    published = len(client.specs)
    removed = client.call("remove", "slider_guided")
    assert removed.accepted and "slider_guided" not in [c.name for c in removed.constraints]
    assert ros_graph.spin_until(lambda: len(client.specs) > published, 10)
    assert client.joints()["rail__slider"].type == "planar"

    published = len(client.specs)
    added = client.call("add", "slider_guided", type="mate", part_a="rail", feature_a="rail_side",
                        part_b="slider", feature_b="slider_guide")
    assert added.accepted, added.reason
    assert "slider_guided" in added.active
    assert ros_graph.spin_until(lambda: len(client.specs) > published, 10)
    slider = client.joints()["rail__slider"]
    assert slider.type == "prismatic"
    assert (slider.translation_lower_m, slider.translation_upper_m) == pytest.approx((-0.05, 0.05), abs=1e-9)

    # Every request is on the topic a session records, with its outcome.
    assert ros_graph.spin_until(lambda: len(client.requests) == 5, 10)
    assert [(r.operation, r.constraint.name, r.accepted) for r in client.requests] == [
        ("list", "", True), ("weak", "door_on_shoulder", True), ("strong", "door_on_shoulder", True),
        ("remove", "slider_guided", True), ("add", "slider_guided", True)]


BAD = {
    "unknown feature": ({"operation": "add", "name": "x", "type": "mate", "feature_a": "rail_top", "feature_b": "nope"},
                        "unknown feature 'nope'"),
    "unknown part": ({"operation": "add", "name": "x", "type": "mate", "feature_a": "rail_top",
                      "feature_b": "slider_bottom", "part_b": "table"}, "unknown part 'table'"),
    "conflicting": ({"operation": "add", "name": "tilt", "type": "align", "feature_a": "rail_side",
                     "feature_b": "slider_bottom"}, "cannot hold together"),
    "range contradicting the scene": ({"operation": "add", "name": "x", "type": "mate", "feature_a": "rail_top",
                                       "feature_b": "slider_bottom", "translation_range_m": [0.06, 0.07]},
                                      "does not overlap the scene's [-50, 50] mm"),
    "remove unknown": ({"operation": "remove", "name": "nothing"}, "unknown relation 'nothing'"),
    "weak unknown": ({"operation": "weak", "name": "nothing"}, "unknown relation 'nothing'"),
    "strong unknown": ({"operation": "strong", "name": "nothing"}, "unknown relation 'nothing'"),
    "unknown operation": ({"operation": "rename", "name": "door_on_pin"}, "unknown operation 'rename'"),
}


def test_each_bad_request_is_refused_with_a_reason_event_and_changes_nothing(client, ros_graph):
    before = state(client.call("list"))
    specs_before = len(client.specs)
    for case, (fields, reason) in BAD.items():
        fields = dict(fields)
        response = client.call(fields.pop("operation"), fields.pop("name"), **fields)
        assert not response.accepted, case
        assert reason in response.reason, (case, response.reason)
        assert state(response) == before, case
    refusals = lambda: [e for e in client.events if e.kind == AssemblyEvent.KIND_REJECTED_INPUT and "refused" in e.message]  # noqa: E731
    assert ros_graph.spin_until(lambda: len(refusals()) == len(BAD), 10)
    assert all(reason in event.message for (_, reason), event in zip(BAD.values(), refusals()))
    assert ros_graph.spin_until(lambda: sum(not r.accepted for r in client.requests) == len(BAD), 10)
    ros_graph.spin_for(0.2)
    assert len(client.specs) == specs_before  # nothing was republished
    assert state(client.call("list")) == before


def test_a_session_recorder_records_the_requests(client, ros_graph, tmp_path):
    output = tmp_path / "session.mcap"
    recorder = ros_graph.add_node(SessionRecorder(context=ros_graph.context, parameter_overrides=[
        Parameter("output", value=str(output)), Parameter("all", value=True)]))
    assert ros_graph.spin_until(lambda: recorder.wants(topics.CONSTRAINT_REQUESTS), 10)
    assert client.call("weak", "door_on_shoulder").accepted
    assert not client.call("remove", "nothing").accepted
    assert ros_graph.spin_until(lambda: topics.CONSTRAINT_REQUESTS in recorder._channels, 10)
    assert ros_graph.spin_until(lambda: recorder.writer.message_count > 0 and len(client.requests) == 2, 10)
    ros_graph.spin_for(0.5)
    recorder.close()
    with open(output, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        recorded = [(m.operation, m.constraint.name, m.accepted, m.reason)
                    for _, _, _, m in reader.iter_decoded_messages(topics=[topics.CONSTRAINT_REQUESTS])]
    assert recorded == [("weak", "door_on_shoulder", True, "relation 'door_on_shoulder' marked weak"),
                        ("remove", "nothing", False, recorded[1][3])]
    assert "unknown relation 'nothing'" in recorded[1][3]


# -- through the shell ----------------------------------------------------------------------------

def run_cli(ros_graph, *arguments, timeout_s=60.0):
    """`virdas constraint ...` as its own process on the test's domain, while this graph spins."""
    process = subprocess.Popen([sys.executable, "-m", "virdas_ros.cli.main", "constraint", *arguments],
                               env=ros_graph.env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    finished = ros_graph.spin_until(lambda: process.poll() is not None, timeout_s)
    if not finished:
        process.kill()
    stdout, stderr = process.communicate()
    assert finished, f"virdas constraint {' '.join(arguments)} did not finish; stderr: {stderr}"
    return process.returncode, stdout, stderr


def test_virdas_constraint_list_add_remove_weak_strong(client, ros_graph):
    code, out, err = run_cli(ros_graph, "list")
    assert code == 0, err
    assert "  door_on_pin: insert post.post_axis -> door.door_pin (strong, captured)" in out
    assert "  post__door: revolute (1 DOF; rotation [-90, 90] deg; from door_on_pin, door_on_shoulder)" in out
    assert "  rail__slider: prismatic (1 DOF; translation [-50, 50] mm; from slider_guided, slider_on_rail)" in out

    code, out, err = run_cli(ros_graph, "weak", "door_on_shoulder")
    assert (code, out.strip()) == (0, "relation 'door_on_shoulder' marked weak"), err
    assert ros_graph.spin_until(lambda: client.joints()["post__door"].type == "cylindrical", 10)
    code, out, err = run_cli(ros_graph, "strong", "door_on_shoulder")
    assert (code, out.strip()) == (0, "relation 'door_on_shoulder' marked strong"), err
    assert ros_graph.spin_until(lambda: client.joints()["post__door"].type == "revolute", 10)
    code, out, err = run_cli(ros_graph, "remove", "slider_guided")
    assert (code, out.strip()) == (0, "relation 'slider_guided' removed"), err
    assert ros_graph.spin_until(lambda: client.joints()["rail__slider"].type == "planar", 10)
    code, out, err = run_cli(ros_graph, "add", "slider_guided", "mate", "rail_side", "slider_guide", "--part-a", "rail")
    assert code == 0, err
    assert out.strip() == "relation 'slider_guided' added (mate rail_side -> slider_guide)"
    assert ros_graph.spin_until(lambda: client.joints()["rail__slider"].type == "prismatic", 10)


def test_virdas_constraint_refuses_bad_requests_and_changes_nothing(client, ros_graph):
    before = state(client.call("list"))
    for arguments, reason in (
            (("add", "x", "mate", "rail_top", "nope"), "unknown feature 'nope'"),
            (("add", "x", "mate", "rail_top", "slider_bottom", "--part-b", "table"), "unknown part 'table'"),
            (("add", "tilt", "align", "rail_side", "slider_bottom"), "cannot hold together"),
            (("add", "x", "mate", "rail_top", "slider_bottom", "--translation-range-m", "0.06", "0.07"),
             "does not overlap the scene's [-50, 50] mm"),
            (("remove", "nothing"), "unknown relation 'nothing'"),
            (("weak", "nothing"), "unknown relation 'nothing'"),
            (("strong", "nothing"), "unknown relation 'nothing'")):
        code, out, err = run_cli(ros_graph, *arguments)
        assert code == 1, (arguments, out, err)
        assert err.startswith(f"virdas constraint {arguments[0]}: refused: ") and reason in err, err
        assert "Traceback" not in err
    assert state(client.call("list")) == before


def test_virdas_constraint_says_so_when_no_graph_answers(ros_graph):
    code, out, err = run_cli(ros_graph, "list", "--timeout", "1.5")
    assert code == 2
    assert err.strip() == ("virdas constraint: error: no constraint manager answers on /assembly/edit_constraint "
                           "within 1.5 s (is a graph running, on this ROS_DOMAIN_ID?)")


def test_virdas_constraint_help_explains_the_verbs():
    result = subprocess.run([sys.executable, "-m", "virdas_ros.cli.main", "constraint", "--help"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0
    for text in ("list", "add", "remove", "weak", "strong", "/assembly/constraint_requests",
                 "virdas constraint weak door_on_shoulder"):
        assert text in result.stdout
    add_help = subprocess.run([sys.executable, "-m", "virdas_ros.cli.main", "constraint", "add", "--help"],
                              capture_output=True, text=True, timeout=60)
    assert "--translation-range-m MIN MAX" in add_help.stdout and "feature on the parent part" in add_help.stdout
