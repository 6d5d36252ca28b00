"""The browser view of a session, drawn with viser: part meshes, joints, contacts, the hand and its spring, panels,
the virtual hand's controls (no rclpy)."""

from __future__ import annotations

import html
from dataclasses import dataclass, field
from typing import Final

import numpy as np

from virdas_ros.physics.scene_loader import LoadedScene
from virdas_ros.view.model import (
    EventList,
    JointGlyph,
    StiffnessView,
    VirtualHand,
    contact_segments,
    highlight_rgb,
    parts_markdown,
    rgb8,
    stiffness_markdown,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
)

HAND_RGB = (40, 160, 60)
SPRING_RGB = (220, 40, 40)
CONTACT_RGB = (230, 30, 200)
JOINT_RGB = (30, 90, 230)
GRASP_HOTKEY: Final = "G"
EVENT_LIST_STYLE = ("max-height: 220px; overflow-y: auto; font-family: monospace; font-size: 11px; "
                    "white-space: pre-wrap; overflow-wrap: anywhere; line-height: 1.35; margin: 0")


@dataclass
class ViewFrame:
    """What changed since the last push; None fields are left as drawn.

    ``parts``: (name, position [m], quaternion (x, y, z, w), com [m], grasped, constrained) per part;
    ``hand``: (position [m], quaternion (x, y, z, w)); ``held_part``: the wrench's part ("" when
    nothing is held); ``contacts``: (positions (N, 3) [m], unit normals (N, 3)); ``joints``: the
    glyphs of every current joint; ``events``: new lines of the event list.
    """

    sim_time_s: float | None = None
    parts: list | None = None
    hand: tuple | None = None
    held_part: str | None = None
    force_n: float | None = None
    contacts: tuple | None = None
    joints: list[JointGlyph] | None = None
    stiffness: StiffnessView | None = None
    events: list[str] = field(default_factory=list)


class ViserSessionView:
    """A viser server showing one scene; :meth:`push` draws a :class:`ViewFrame` (from any thread)."""

    def __init__(self, scene: LoadedScene, *, host: str = "127.0.0.1", port: int = 8080,
                 virtual_hand: VirtualHand | None = None, title: str | None = None) -> None:
        import viser

        self.scene = scene
        self.server = viser.ViserServer(host=host, port=port, label=title or f"VIRDAS {scene.spec.name}", verbose=False)
        self.host = host
        self.virtual_hand = virtual_hand
        self.events = EventList()
        self.frames_pushed = 0
        self._held = ""
        self._part_colors = {part.name: rgb8(part.spec.color_rgba) for part in scene.parts}
        self._com: dict[str, np.ndarray] = {}
        self._hand_position_m: np.ndarray | None = None
        self._joint_handles: list = []
        self._build_scene()
        self._build_panels()
        if virtual_hand is not None:
            self._build_virtual_hand(virtual_hand)

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def url(self) -> str:
        host = "localhost" if self.host in ("127.0.0.1", "::1", "localhost") else self.host
        return f"http://{host}:{self.port}/"

    @property
    def client_count(self) -> int:
        return len(self.server.get_clients())

    # -- building --------------------------------------------------------------------------

    def _extent(self) -> tuple[np.ndarray, float]:
        corners = []
        for part in self.scene.parts:
            bounds = part.mesh.bounds  # part frame [m]
            corners.append((part.spec.part2world[:3, :3] @ bounds.T).T + part.spec.part2world[:3, 3])
        points = np.concatenate(corners)
        low, high = points.min(axis=0), points.max(axis=0)
        return 0.5 * (low + high), float(np.linalg.norm(high - low))

    def _build_scene(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        # The client's fog starts a few metres from the camera's defaults; at the centimetres of a
        # part the whole scene sank into it (washed out to white).
        scene.configure_fog(near=10.0, far=20.0, enabled=False)
        scene.configure_environment_map(hdri=None)
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        scene.add_light_ambient("/ambient", intensity=1.2)  # no environment map: fill the shadowed sides
        center_m, size_m = self._extent()
        self.center_m, self.size_m = center_m, max(size_m, 0.02)
        # A three-quarter view from the front right, the scene filling the view: the parts are
        # a few centimetres across, the camera's defaults are metres away.
        camera = self.server.initial_camera
        camera.look_at = tuple(center_m)
        camera.position = tuple(center_m + self.size_m * np.array([0.45, -0.75, 0.5]))
        camera.up = (0.0, 0.0, 1.0)
        grid_m = float(np.ceil(self.size_m * 20.0) / 10.0)
        scene.add_grid("/ground", width=grid_m, height=grid_m, cell_size=0.01, section_size=0.05, plane="xy",
                       position=(float(center_m[0]), float(center_m[1]), self.scene.spec.ground.height_m))
        self._part_handles = {}
        for part in self.scene.parts:
            position, rotation = part.spec.part2world[:3, 3], part.spec.part2world[:3, :3]
            from scipy.spatial.transform import Rotation

            handle = scene.add_mesh_simple(
                f"/parts/{part.name}", vertices=np.asarray(part.mesh.vertices), faces=np.asarray(part.mesh.faces),
                color=self._part_colors[part.name], flat_shading=False,
                position=tuple(position), wxyz=tuple(xyzw_to_wxyz(Rotation.from_matrix(rotation).as_quat())))
            self._part_handles[part.name] = handle
        self._hand_marker = scene.add_icosphere("/hand/marker", radius=0.003, color=HAND_RGB, visible=False)
        self._hand_frame = scene.add_frame("/hand/marker/axes", axes_length=0.012, axes_radius=0.0006, origin_radius=0.0)
        self._spring = scene.add_line_segments("/hand/spring", points=np.zeros((1, 2, 3), np.float32), colors=SPRING_RGB,
                                               thickness=2.5, thickness_units="screen", visible=False)
        self._contact_points = scene.add_point_cloud("/contacts/points", points=np.zeros((1, 3), np.float32),
                                                     colors=CONTACT_RGB, point_size=0.0015, visible=False)
        self._contact_normals = scene.add_line_segments("/contacts/normals", points=np.zeros((1, 2, 3), np.float32),
                                                        colors=CONTACT_RGB, thickness=1.5, thickness_units="screen",
                                                        visible=False)

    def _build_panels(self) -> None:
        gui = self.server.gui
        gui.add_markdown(f"**{self.scene.spec.name}**: {html.escape(self.scene.spec.source)}")
        with gui.add_folder("Parts"):
            self._parts_text = gui.add_markdown(parts_markdown([], None))
        with gui.add_folder("Stiffness"):
            self._stiffness_text = gui.add_markdown(stiffness_markdown(None))
        with gui.add_folder("Events"):
            self._event_count = gui.add_markdown("0 events")
            self._event_list = gui.add_html(self._events_html())

    def _build_virtual_hand(self, hand: VirtualHand) -> None:
        gui = self.server.gui
        position_m, quaternion_xyzw, _grasping = hand.sample()
        self._gizmo = self.server.scene.add_transform_controls(
            "/virtual_hand", scale=0.03, line_width=2.0, position=tuple(position_m),
            wxyz=tuple(xyzw_to_wxyz(quaternion_xyzw)), depth_test=False)

        @self._gizmo.on_update
        def _(_event) -> None:
            hand.set_pose(np.asarray(self._gizmo.position), wxyz_to_xyzw(self._gizmo.wxyz))

        with gui.add_folder("Virtual hand"):
            gui.add_markdown("Drag the gizmo to move the hand; the button or the "
                             f"**{GRASP_HOTKEY}** key closes and opens it.")
            self._grasp_button = gui.add_button("Grasp / release (G)", hint="close or open the virtual glove")
            self._grasp_text = gui.add_markdown("hand **open**")

        def toggle(_event=None) -> None:
            grasping = hand.toggle_grasp()
            self._grasp_text.content = f"hand **{'closed' if grasping else 'open'}**"

        self._grasp_button.on_click(toggle)
        self._grasp_command = gui.add_command("Grasp / release", description="close or open the virtual glove",
                                              hotkey=GRASP_HOTKEY)
        self._grasp_command.on_trigger(toggle)

    def _events_html(self) -> str:
        body = "\n".join(html.escape(line) for line in self.events.lines) or "no events yet"
        return f'<div id="virdas-events" style="{EVENT_LIST_STYLE}">{body}</div>'

    # -- updates ---------------------------------------------------------------------------

    def push(self, frame: ViewFrame) -> None:
        """Draw what ``frame`` holds, as one batch of websocket messages."""
        with self.server.atomic():
            if frame.parts is not None:
                self._push_parts(frame.parts, frame.sim_time_s)
            if frame.held_part is not None and frame.held_part != self._held:
                self._set_held(frame.held_part)
            if frame.hand is not None:
                self._hand_position_m = np.asarray(frame.hand[0], dtype=float)
                self._hand_marker.position = tuple(self._hand_position_m)
                self._hand_marker.wxyz = tuple(xyzw_to_wxyz(frame.hand[1]))
                self._hand_marker.visible = True
            if frame.hand is not None or frame.parts is not None or frame.held_part is not None:
                self._push_spring()
            if frame.contacts is not None:
                self._push_contacts(*frame.contacts)
            if frame.joints is not None:
                self._push_joints(frame.joints)
            if frame.stiffness is not None:
                self._stiffness_text.content = stiffness_markdown(frame.stiffness)
            if frame.events:
                for line in frame.events:
                    self.events.add(line)
                self._event_count.content = f"{self.events.count} events (newest first)"
                self._event_list.content = self._events_html()
        self.frames_pushed += 1

    def _push_parts(self, parts: list, sim_time_s: float | None) -> None:
        rows = []
        for name, position_m, quaternion_xyzw, com_m, grasped, constrained in parts:
            handle = self._part_handles.get(name)
            if handle is None:
                continue
            handle.position = _floats3(position_m)
            handle.wxyz = _floats4(xyzw_to_wxyz(quaternion_xyzw))
            self._com[name] = np.asarray(com_m, dtype=float)
            rows.append((name, np.asarray(position_m, dtype=float), grasped, constrained))
        self._parts_text.content = parts_markdown(rows, sim_time_s)

    def _set_held(self, held: str) -> None:
        if self._held in self._part_handles:
            self._part_handles[self._held].color = self._part_colors[self._held]
        if held in self._part_handles:
            spec = self.scene.part(held).spec
            self._part_handles[held].color = highlight_rgb(spec.color_rgba)
        self._held = held

    def _push_spring(self) -> None:
        com = self._com.get(self._held)
        if not self._held or com is None or self._hand_position_m is None:
            self._spring.visible = False
            return
        self._spring.points = np.array([[self._hand_position_m, com]], dtype=np.float32)
        self._spring.visible = True

    def _push_contacts(self, positions_m: np.ndarray, normals: np.ndarray) -> None:
        if len(positions_m) == 0:
            self._contact_points.visible = False
            self._contact_normals.visible = False
            return
        self._contact_points.points = np.asarray(positions_m, dtype=np.float32)
        self._contact_points.colors = np.tile(np.array(CONTACT_RGB, np.uint8), (len(positions_m), 1))
        self._contact_normals.points = contact_segments(positions_m, normals, 0.008).astype(np.float32)
        self._contact_normals.colors = np.tile(np.array(CONTACT_RGB, np.uint8), (len(positions_m), 2, 1))
        self._contact_points.visible = True
        self._contact_normals.visible = True

    def _push_joints(self, glyphs: list[JointGlyph]) -> None:
        scene = self.server.scene
        for handle in self._joint_handles:
            handle.remove()
        self._joint_handles = []
        for glyph in glyphs:
            # Under the parent part's node: the geometry is in the parent's frame and moves with it.
            root = (f"/parts/{glyph.parent}/joint_{glyph.name}" if glyph.parent in self._part_handles
                    else f"/joints/{glyph.name}")
            if glyph.axis_segment_m is not None:
                self._joint_handles.append(scene.add_line_segments(
                    f"{root}/axis", points=glyph.axis_segment_m[None].astype(np.float32), colors=JOINT_RGB,
                    thickness=3.0, thickness_units="screen"))
            if glyph.plane_center_m is not None:
                if glyph.plane_wxyz is None:  # joint_glyph gives both
                    raise ValueError(f"joint {glyph.name!r}: a plane glyph without its orientation")
                self._joint_handles.append(scene.add_box(
                    f"{root}/plane", dimensions=(0.04, 0.04, 0.0004), color=JOINT_RGB, opacity=0.35,
                    position=tuple(glyph.plane_center_m), wxyz=tuple(glyph.plane_wxyz)))
            if glyph.center_m is not None:
                self._joint_handles.append(scene.add_icosphere(
                    f"{root}/center", radius=0.002, color=JOINT_RGB, position=tuple(glyph.center_m)))
            anchor = next((p for p in (glyph.center_m, glyph.plane_center_m,
                                       None if glyph.axis_segment_m is None else glyph.axis_segment_m[1]) if p is not None), None)
            if anchor is not None:
                self._joint_handles.append(scene.add_label(f"{root}/label", f"{glyph.name} ({glyph.joint_type})",
                                                           position=tuple(anchor)))

    def stop(self) -> None:
        self.server.stop()


def _floats3(values) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in values)
    return x, y, z


def _floats4(values) -> tuple[float, float, float, float]:
    w, x, y, z = (float(v) for v in values)
    return w, x, y, z
