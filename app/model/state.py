"""The session's value types: placed agents, the editable state (one undo entry), and what
one time step shows (all frozen; actions make new ones); the time range a session covers."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from cobev.geometry import se2_inverse, se2_matrix, transform_poses
from cobev.scenarios.augment import Augmentation
from cobev.sensing import BevObservation, LidarScan

#: Time offsets relative to frame0 the slider covers (observation and planning window).
T_MIN, T_MAX = -29, 10
#: At most this many vehicles a session offers as communicators (``Session.comm_choices``).
MAX_COMM_CHOICES = 8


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
