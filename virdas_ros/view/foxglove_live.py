"""The session served live to the Foxglove app with foxglove-sdk: the graph's topics as ROS 2 CDR,
part meshes as scene entities (no rclpy)."""

from __future__ import annotations

import threading
import time

from virdas_ros.bag.schemas import message_definition
from virdas_ros.physics.scene_loader import LoadedScene
from virdas_ros.ros.names import SCENE_FRAME

SCENE_TOPIC = "/view/scene"            # foxglove.SceneUpdate: one model entity per part, in the part's frame
TRANSFORMS_TOPIC = "/view/transforms"  # foxglove.FrameTransforms: scene frame -> each part's frame
SCENE_REPEAT_S = 2.0                   # the meshes are sent again this often, for panels opened late


def part_frame_id(name: str) -> str:
    return f"part/{name}"


class FoxgloveLive:
    """A foxglove-sdk websocket server on its own context; :meth:`log` forwards serialized messages."""

    def __init__(self, scene: LoadedScene, *, host: str = "127.0.0.1", port: int = 8765) -> None:
        import foxglove

        self._foxglove = foxglove
        self.scene = scene
        self.context = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict[str, object] = {}
        self._scene_sent_s = -float("inf")
        self.messages_logged = 0
        self._models = {part.name: part.mesh.export(file_type="stl") for part in scene.parts}
        self._scene_channel = foxglove.channels.SceneUpdateChannel(SCENE_TOPIC, context=self.context)
        self._transforms_channel = foxglove.channels.FrameTransformsChannel(TRANSFORMS_TOPIC, context=self.context)
        view = self

        class Listener(foxglove.websocket.ServerListener):
            def on_subscribe(self, client, channel) -> None:
                if channel.topic == SCENE_TOPIC:
                    view._scene_sent_s = -float("inf")  # send the meshes at the next push

        self.server = foxglove.start_server(name=f"VIRDAS {scene.spec.name}", host=host, port=port,
                                            context=self.context, server_listener=Listener())

    @property
    def port(self) -> int:
        return int(self.server.port)

    def channel(self, topic: str, type_name: str):
        """The CDR channel of ``topic`` with the ros2msg schema of ``type_name`` ("pkg/msg/Name")."""
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                schema = self._foxglove.Schema(name=type_name, encoding="ros2msg",
                                               data=message_definition(type_name).encode())
                channel = self._channels[topic] = self._foxglove.Channel(
                    topic, schema=schema, message_encoding="cdr", context=self.context)
            return channel

    def log(self, topic: str, type_name: str, cdr: bytes, log_time_ns: int) -> None:
        self.channel(topic, type_name).log(bytes(cdr), log_time=int(log_time_ns))
        self.messages_logged += 1

    def log_parts(self, parts: list, log_time_ns: int) -> None:
        """Frame transforms of the parts ((name, position [m], quaternion (x, y, z, w), ...) each) and,
        every SCENE_REPEAT_S or when a panel subscribes, the meshes."""
        from foxglove import messages as schemas

        stamp = schemas.Timestamp.from_epoch_secs(log_time_ns * 1e-9)
        transforms = [schemas.FrameTransform(
            timestamp=stamp, parent_frame_id=SCENE_FRAME, child_frame_id=part_frame_id(name),
            translation=schemas.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            rotation=schemas.Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])))
            for name, p, q, *_ in parts]
        self._transforms_channel.log(schemas.FrameTransforms(transforms=transforms), log_time=int(log_time_ns))
        now_s = time.monotonic()
        if now_s - self._scene_sent_s >= SCENE_REPEAT_S:
            self._scene_sent_s = now_s
            self._scene_channel.log(self.scene_update(stamp), log_time=int(log_time_ns))

    def scene_update(self, stamp=None):
        """One SceneUpdate with each part's mesh (STL, metres) as a model entity in the part's frame."""
        from foxglove import messages as schemas

        entities = []
        for part in self.scene.parts:
            r, g, b, a = (float(v) for v in part.spec.color_rgba)
            entities.append(schemas.SceneEntity(
                timestamp=stamp, frame_id=part_frame_id(part.name), id=part.name, frame_locked=True,
                models=[schemas.ModelPrimitive(
                    pose=schemas.Pose(position=schemas.Vector3(x=0.0, y=0.0, z=0.0),
                                      orientation=schemas.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)),
                    scale=schemas.Vector3(x=1.0, y=1.0, z=1.0), color=schemas.Color(r=r, g=g, b=b, a=a),
                    override_color=True, media_type="model/stl", data=self._models[part.name])]))
        return schemas.SceneUpdate(entities=entities)

    def client_channels(self) -> list[str]:
        with self._lock:
            return sorted(self._channels)

    def stop(self) -> None:
        self.server.stop()

