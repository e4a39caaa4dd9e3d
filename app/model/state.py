"""The session's value types: placed agents, the editable state (one undo entry), and what
one time step shows. All frozen; actions make new ones."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cobev.geometry import se2_inverse, se2_matrix, transform_poses
from cobev.scenarios.augment import Augmentation
from cobev.sensing import BevObservation, LidarScan


@dataclass(frozen=True, eq=False)
class Placed:
    """An agent the user (or the generator) added: an occluder box or a pedestrian.

    Attributes:
        kind: ``"occluder"`` or ``"pedestrian"``.
        track_id: its track id in the edited recording (``A<n>`` / ``PA<n>``).
        frames: (F,) int64 consecutive frames.
        poses: (F, 3) float64 world (x, y, yaw).
        size: (length, width) metres.
        origin: ``"manual"`` or ``"adversarial"``.
    """

    kind: str
    track_id: str
    frames: np.ndarray
    poses: np.ndarray
    size: tuple[float, float]
    origin: str = "manual"

    def pose_at(self, frame: int) -> np.ndarray:
        i = int(np.clip(frame - self.frames[0], 0, len(self.frames) - 1))
        return self.poses[i]

    def moved(self, frame: int, pose: np.ndarray) -> Placed:
        """The whole track moved rigidly so that its pose at ``frame`` becomes ``pose``."""
        delta = se2_matrix(*pose) @ se2_inverse(se2_matrix(*self.pose_at(frame)))
        return replace(self, poses=transform_poses(delta, self.poses))

    def augmentation(self, target_id: str, frame0: int) -> Augmentation:
        if self.kind == "occluder":
            return Augmentation.manual(
                target_id,
                frame0,
                self.frames,
                self.poses,
                occluder_size=self.size,
                occluder_id=self.track_id,
            )
        return Augmentation.manual(
            target_id,
            frame0,
            pedestrian_frames=self.frames,
            pedestrian_poses=self.poses,
            pedestrian_id=self.track_id,
            pedestrian_size_m=self.size[0],
        )


@dataclass(frozen=True)
class EditState:
    """What the user can change (one undo entry).

    Attributes:
        comm: agent indices switched on as supporters, ascending.
        mode: one of ``cobev.pipeline.MODES``.
        selection: selection rule name.
        extraction: extraction strategy name.
        placed: added occluders and pedestrians.
    """

    comm: tuple[int, ...]
    mode: str = "uncertainty"
    selection: str = "more_concerned"
    extraction: str = "min"
    placed: tuple[Placed, ...] = ()


@dataclass(frozen=True, eq=False)
class FrameView:
    """What to draw at one time step.

    Attributes:
        t: time offset from frame0; frame: frame id.
        agent_index, xy, yaw, length, width: the boxes present (world frame).
        roles: (K,) role names (``ego``, ``comm``, ``idle``, ``other``, ``pedestrian``, ``added``).
        unseen: (K,) bool, never seen by the ego in the observation window.
        sensors: agents whose scans and rasters follow (ego first, then the supporters on).
        scans, observations: one per sensor (None where the sensor is absent at the frame).
        recorded_ego: in the planning window of a played view (:func:`played_view`), the ego's
            recorded (x, y, yaw) at the frame, "what the driver did" (its box in ``xy`` /
            ``yaw`` is on the chosen plan); None otherwise.
    """

    t: int
    frame: int
    agent_index: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    length: np.ndarray
    width: np.ndarray
    roles: tuple[str, ...]
    unseen: np.ndarray
    sensors: tuple[int, ...]
    scans: tuple[LidarScan | None, ...]
    observations: tuple[BevObservation | None, ...]
    recorded_ego: np.ndarray | None = None


def played_view(view: FrameView, ego: int, plan_world: np.ndarray | None) -> FrameView:
    """``view`` with the ego where the chosen plan takes it: in the planning window (t >= 1)
    the ego's box is at ``plan_world[t - 1]`` (the chosen candidate's (T, 3) world poses) and
    its recorded pose is kept in ``recorded_ego``; before it, or without a plan, ``view``.

    The boxes the collision check judges are the plan's, so what plays out is what the mode
    decided (the recorded track replayed showed a "safe" plan driving into the pedestrian)."""
    if plan_world is None or view.t < 1 or ego not in view.agent_index:
        return view
    i = int(np.flatnonzero(view.agent_index == ego)[0])
    pose = np.asarray(plan_world, dtype=np.float64)[min(view.t, len(plan_world)) - 1]
    xy, yaw = view.xy.copy(), view.yaw.copy()
    recorded = np.array([xy[i, 0], xy[i, 1], yaw[i]])
    xy[i], yaw[i] = pose[:2], pose[2]
    return replace(view, xy=xy, yaw=yaw, recorded_ego=recorded)


#: Version tag of the shared-link format (``?view=...``).
LINK_VERSION = 1


@dataclass(frozen=True)
class LinkState:
    """What a shared link restores: the scenario, the time, the mode, the communicators and
    the placed agents.

    Attributes:
        scene, recording, frame0, ego_id: the scenario's identity (as in the index).
        t: time offset from frame0.
        mode, selection, extraction: as in ``EditState``.
        comm_ids: track ids of the communicators switched on.
        placed: (kind, track_id, origin, frames (F,), poses (F, 3), size) per placed agent.
    """

    scene: str
    recording: str
    frame0: int
    ego_id: str
    t: int
    mode: str
    selection: str
    extraction: str
    comm_ids: tuple[str, ...]
    placed: tuple[Placed, ...] = ()


def encode_link(link: LinkState) -> str:
    """``LinkState`` -> URL-safe text (JSON, zlib, base64url; poses rounded to 1 cm / 1 mrad)."""
    import base64
    import json
    import zlib

    doc = {
        "v": LINK_VERSION,
        "sc": [link.scene, link.recording, int(link.frame0), link.ego_id],
        "t": int(link.t),
        "m": [link.mode, link.selection, link.extraction],
        "c": list(link.comm_ids),
        "p": [
            [
                p.kind,
                p.track_id,
                p.origin,
                int(p.frames[0]),
                [round(float(v), 3) for v in p.size],
                np.round(np.asarray(p.poses) * [100, 100, 1000]).astype(int).ravel().tolist(),
            ]
            for p in link.placed
        ],
    }
    raw = zlib.compress(json.dumps(doc, separators=(",", ":")).encode(), 9)
    return base64.urlsafe_b64encode(raw).decode().rstrip("=")


def decode_link(text: str) -> LinkState:
    """The inverse of :func:`encode_link`; a ValueError naming the broken field otherwise."""
    import base64
    import binascii
    import json
    import zlib

    try:
        raw = base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))
        doc = json.loads(zlib.decompress(raw))
    except (binascii.Error, zlib.error, ValueError) as exc:
        raise ValueError(f"link: 'view' is not a dashboard link ({exc})") from None
    if not isinstance(doc, dict) or doc.get("v") != LINK_VERSION:
        raise ValueError(f"link: unsupported version {doc.get('v') if isinstance(doc, dict) else doc!r}")

    def field(name, check):
        if name not in doc or not check(doc[name]):
            raise ValueError(f"link: field {name!r} is missing or malformed")
        return doc[name]

    sc = field("sc", lambda v: isinstance(v, list) and len(v) == 4)
    t = field("t", lambda v: isinstance(v, int))
    m = field("m", lambda v: isinstance(v, list) and len(v) == 3 and all(isinstance(x, str) for x in v))
    c = field("c", lambda v: isinstance(v, list) and all(isinstance(x, str) for x in v))
    placed = []
    for i, row in enumerate(field("p", lambda v: isinstance(v, list))):
        try:
            kind, tid, origin, f0, size, flat = row
            poses = np.asarray(flat, dtype=np.float64).reshape(-1, 3) / [100, 100, 1000]
            frames = np.arange(int(f0), int(f0) + len(poses), dtype=np.int64)
            if kind not in ("occluder", "pedestrian") or len(poses) == 0:
                raise ValueError(kind)
            placed.append(
                Placed(str(kind), str(tid), frames, poses, (float(size[0]), float(size[1])),
                       str(origin))
            )
        except (TypeError, ValueError, IndexError):
            raise ValueError(f"link: placed agent {i} ('p'[{i}]) is malformed") from None
    return LinkState(
        str(sc[0]), str(sc[1]), int(sc[2]), str(sc[3]), t, m[0], m[1], m[2], tuple(c),
        tuple(placed),
    )
