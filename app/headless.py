"""A browser stand-in for tests and benchmarks: a websocket client that speaks just enough of
viser's protocol to become a connected client. It reports a camera, decodes the metadata of every
message the server sends (type, scene node name, GUI uuid and label; binary buffers skipped), and
can send what a browser sends when a user edits a widget or drags a gizmo. No rendering.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import msgspec
import viser
import zstandard
from websockets.sync.client import connect


@dataclass(frozen=True)
class Received:
    """One message from the server: arrival time (``time.perf_counter``), type, node name or
    GUI uuid, owner stamp, and the GUI label when it has one."""

    time: float
    type: str
    name: str
    owner: str
    label: str


def decode_bundle(data: bytes) -> list[dict]:
    """The message dicts of one websocket frame (viser's zstd + msgpack wire format)."""
    inner_len = int.from_bytes(data[0:8], "little")
    comp_len = int.from_bytes(data[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        data[16 : 16 + comp_len], max_output_size=inner_len
    )
    return list(msgspec.msgpack.decode(inner).get("messages", ()))


class HeadlessClient:
    """Connect to a viser server on ``127.0.0.1:port`` as one client.

    Attributes:
        messages: number of messages received so far.
        bytes: their total size.
    """

    def __init__(self, port: int, host: str = "127.0.0.1") -> None:
        self.ws = connect(
            f"ws://{host}:{port}",
            subprotocols=[f"viser-v{viser.__version__}"],
            max_size=None,
            open_timeout=10,
        )
        self.messages = 0
        self.bytes = 0
        self.received: list[Received] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()
        self.send_camera()

    def send_camera(self, position=(0.0, -0.01, 100.0), look_at=(0.0, 0.0, 0.0)) -> None:
        """Report a top-down camera (the server counts a client as connected after this)."""
        self.ws.send(
            msgspec.msgpack.encode(
                {
                    "type": "ViewerCameraMessage",
                    "wxyz": (1.0, 0.0, 0.0, 0.0),
                    "position": position,
                    "fov": 1.0,
                    "near": 0.01,
                    "far": 1000.0,
                    "image_height": 720,
                    "image_width": 1280,
                    "look_at": look_at,
                    "up_direction": (0.0, 1.0, 0.0),
                }
            )
        )

    def _drain(self) -> None:
        try:
            while True:
                msg = self.ws.recv()
                now = time.perf_counter()
                rows = []
                for m in decode_bundle(msg):
                    props = m.get("props") if isinstance(m.get("props"), dict) else {}
                    rows.append(
                        Received(
                            now,
                            str(m.get("type", "")),
                            str(m.get("name") or m.get("uuid") or ""),
                            str(m.get("owner", "")),
                            str(props.get("label", "")),
                        )
                    )
                with self._cond:
                    self.messages += 1
                    self.bytes += len(msg)
                    self.received += rows
                    del self.received[:-20000]
                    self._cond.notify_all()
        except Exception:  # noqa: BLE001 - the connection closed
            return

    def wait_for(self, pred, since: float, timeout_s: float = 10.0) -> Received:
        """The first message received after ``since`` that satisfies ``pred``."""
        deadline = time.perf_counter() + timeout_s
        with self._cond:
            while True:
                for r in self.received:
                    if r.time >= since and pred(r):
                        return r
                left = deadline - time.perf_counter()
                if left <= 0:
                    raise TimeoutError("no matching message from the server")
                self._cond.wait(left)

    def node_received(self, name: str, since: float, timeout_s: float = 10.0) -> float:
        """Arrival time of the next message about scene node ``name`` after ``since``."""
        return self.wait_for(
            lambda r: r.name == name and "Gui" not in r.type, since, timeout_s
        ).time

    def gui_uuid(self, label: str) -> str:
        """uuid of the GUI element with ``label`` (the latest one created)."""
        with self._cond:
            for r in reversed(self.received):
                if r.label == label and r.type.startswith("Gui"):
                    return r.name
        raise KeyError(f"no GUI element labelled {label!r}")

    def set_gui(self, label: str, value) -> float:
        """Send what a browser sends when the user sets a widget's value; returns the send time."""
        msg = {
            "type": "GuiUpdateMessage",
            "uuid": self.gui_uuid(label),
            "updates": {"value": value},
        }
        t = time.perf_counter()
        self.ws.send(msgspec.msgpack.encode(msg))
        return t

    def drag(self, name: str, position, wxyz, owner: str) -> float:
        """Send a gizmo pose update (as during a drag); returns the send time."""
        msg = {
            "type": "TransformControlsUpdateMessage",
            "name": name,
            "wxyz": tuple(float(v) for v in wxyz),
            "position": tuple(float(v) for v in position),
            "owner": owner,
        }
        t = time.perf_counter()
        self.ws.send(msgspec.msgpack.encode(msg))
        return t

    def close(self) -> None:
        self.ws.close()
        self._thread.join(timeout=5)
