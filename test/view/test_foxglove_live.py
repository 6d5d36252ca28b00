"""The Foxglove live option: a client of the Foxglove websocket protocol subscribes to the part states
that the physics publishes, decodes them as ROS 2 CDR, and finds the parts' meshes on the scene channel."""

from __future__ import annotations

import json
import struct
import threading
from pathlib import Path

import numpy as np
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message

from virdas_msgs.msg import PartStateArray

REPOSITORY = Path(__file__).resolve().parents[2]
SCENE = REPOSITORY / "scenes" / "peg_in_hole.yaml"
SUBPROTOCOL = "foxglove.sdk.v1"  # the Foxglove websocket protocol as foxglove-sdk names it
OP_MESSAGE_DATA = 0x01


class FoxgloveClient:
    """The client side of the Foxglove websocket protocol: advertisements in, subscriptions out, binary message data in."""

    def __init__(self, url: str) -> None:
        from websockets.sync.client import connect

        self.socket = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=30, max_size=64 * 1024 * 1024)
        self.channels: dict[int, dict] = {}
        self.messages: list[tuple[int, int, bytes]] = []  # (subscription id, log time [ns], payload)
        self.server_info: dict | None = None
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for frame in self.socket:
                with self._lock:
                    if isinstance(frame, str):
                        message = json.loads(frame)
                        if message["op"] == "serverInfo":
                            self.server_info = message
                        elif message["op"] == "advertise":
                            self.channels.update({c["id"]: c for c in message["channels"]})
                    elif frame[0] == OP_MESSAGE_DATA:
                        subscription_id, log_time_ns = struct.unpack_from("<IQ", frame, 1)
                        self.messages.append((subscription_id, log_time_ns, bytes(frame[13:])))
        except Exception:  # closed
            pass

    def channel(self, topic: str) -> dict | None:
        with self._lock:
            return next((c for c in self.channels.values() if c["topic"] == topic), None)

    def subscribe(self, subscription_id: int, channel_id: int) -> None:
        self.socket.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": subscription_id, "channelId": channel_id}]}))

    def received(self, subscription_id: int) -> list[bytes]:
        with self._lock:
            return [payload for sid, _, payload in self.messages if sid == subscription_id]

    def close(self) -> None:
        self.socket.close()


def test_a_foxglove_client_decodes_the_part_states(ros_graph, port):
    from virdas_ros.nodes.physics import PhysicsNode
    from virdas_ros.nodes.web_view import WebViewNode

    ros_graph.add_node(PhysicsNode(context=ros_graph.context, parameter_overrides=[
        Parameter("scene", value=str(SCENE))]))
    view = ros_graph.add_node(WebViewNode(context=ros_graph.context, parameter_overrides=[
        Parameter("scene", value=str(SCENE)), Parameter("port", value=port), Parameter("foxglove", value=True),
        Parameter("foxglove_port", value=0)]))
    client = FoxgloveClient(f"ws://127.0.0.1:{view.foxglove.port}")
    try:
        assert ros_graph.spin_until(lambda: client.channel("/parts/states") is not None
                                    and client.channel("/view/scene") is not None, timeout_s=30), client.channels
        states, scene = client.channel("/parts/states"), client.channel("/view/scene")
        assert client.server_info is not None and client.server_info["name"] == "VIRDAS peg_in_hole"
        assert (states["encoding"], states["schemaName"], states["schemaEncoding"]) == (
            "cdr", "virdas_msgs/msg/PartStateArray", "ros2msg")
        assert "geometry_msgs/Pose pose" in states["schema"]  # the message definition, as in an MCAP file
        assert scene["schemaName"] == "foxglove.SceneUpdate"
        client.subscribe(1, states["id"])
        client.subscribe(2, scene["id"])
        assert ros_graph.spin_until(lambda: len(client.received(1)) >= 5 and client.received(2), timeout_s=30)
    finally:
        client.close()

    decoded = [deserialize_message(payload, PartStateArray) for payload in client.received(1)]
    for message in decoded:
        assert [part.name for part in message.parts] == ["block", "peg"]
    # The peg stands where the scene puts it (it does not fall: it rests on the ground).
    peg = decoded[-1].parts[1]
    np.testing.assert_allclose([peg.pose.position.x, peg.pose.position.y, peg.pose.position.z], [0.05, 0.0, 0.015], atol=5e-4)
    stamps_s = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in decoded]
    assert stamps_s == sorted(stamps_s) and stamps_s[-1] > stamps_s[0]  # the newest state each time, in order
    scene_update = client.received(2)[0]
    assert b"model/stl" in scene_update and b"part/peg" in scene_update  # the meshes, each in its part's frame
