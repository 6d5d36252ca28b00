"""A websocket client of viser's protocol, as the page speaks it: decodes what the server sends,
sends gizmo drags, button clicks and commands."""

from __future__ import annotations

import threading
import time

import msgspec
import zstandard


def decode_frame(frame: bytes) -> list[dict]:
    """The messages of one server-to-client frame: [8 bytes size][8 bytes compressed size][zstd msgpack]..."""
    size = int.from_bytes(frame[0:8], "little")
    compressed_size = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(frame[16:16 + compressed_size], max_output_size=size)
    return list(msgspec.msgpack.decode(inner)["messages"])


class ViserClient:
    """Connects to ``ws://host:port``; a context manager. :attr:`messages` holds every decoded message."""

    def __init__(self, url: str, open_timeout_s: float = 30.0) -> None:
        import viser

        self.url = url.replace("http://", "ws://", 1)
        self.subprotocol = f"viser-v{viser.__version__}"
        self.open_timeout_s = open_timeout_s
        self.messages: list[dict] = []
        self._lock = threading.Lock()

    def __enter__(self) -> ViserClient:
        from websockets.sync.client import connect
        from websockets.typing import Subprotocol

        self._socket = connect(self.url, subprotocols=[Subprotocol(self.subprotocol)], max_size=64 * 1024 * 1024,
                               open_timeout=self.open_timeout_s, compression=None)
        self._reader = threading.Thread(target=self._read, name="viser-client", daemon=True)
        self._reader.start()
        # The server counts a client as connected at its first camera report, as the page sends it.
        self.send("ViewerCameraMessage", wxyz=(1.0, 0.0, 0.0, 0.0), position=(0.2, -0.2, 0.2), fov=1.0, near=0.01,
                  far=100.0, image_height=800, image_width=1280, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0))
        return self

    def _read(self) -> None:
        try:
            for frame in self._socket:
                if isinstance(frame, bytes):
                    decoded = decode_frame(frame)
                    with self._lock:
                        self.messages.extend(decoded)
        except Exception:  # closed
            pass

    def send(self, message_type: str, **fields) -> None:
        """One client-to-server message: msgpack of its fields and its ``type``."""
        self._socket.send(msgspec.msgpack.encode({"type": message_type, **fields}))

    def find(self, message_type: str, **match) -> dict | None:
        """The last message of ``message_type`` whose fields (or props) hold ``match``."""
        with self._lock:
            messages = list(self.messages)
        for message in reversed(messages):
            if message.get("type") != message_type:
                continue
            props = message.get("props") or {}
            if all(message.get(k, props.get(k)) == v for k, v in match.items()):
                return message
        return None

    def wait_for(self, message_type: str, timeout_s: float = 30.0, **match) -> dict:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            found = self.find(message_type, **match)
            if found is not None:
                return found
            time.sleep(0.02)  # the reader thread fills the list; nothing to wait on but it
        raise TimeoutError(f"no {message_type} {match} from {self.url} within {timeout_s} s")

    def drag_gizmo(self, name: str, position_m, wxyz=(1.0, 0.0, 0.0, 0.0)) -> None:
        """What the page sends while the user drags the transform gizmo ``name``."""
        self.send("TransformControlsUpdateMessage", name=name, wxyz=tuple(float(v) for v in wxyz),
                  position=tuple(float(v) for v in position_m), owner="")

    def click_button(self, label: str) -> None:
        button = self.wait_for("GuiButtonMessage", label=label)
        self.send("GuiUpdateMessage", uuid=button["uuid"], updates={"value": True})

    def press_hotkey(self, hotkey: str) -> None:
        """Trigger the command bound to ``hotkey``, as the page does on that key."""
        command = self.wait_for("RegisterCommandMessage", hotkey=hotkey)
        self.send("CommandTriggerMessage", uuid=command["uuid"])

    def __exit__(self, *exc_info) -> None:
        self._socket.close()
