"""Scenario windows: 3 s observed + 1 s planned at 10 Hz, an ego and its supporters.

Conventions (docs/conventions.md): ``frame0`` is the last observed frame (t = 0); the
observation frames are t = -29..0, the planning frames t = 1..10. Eligible egos are vehicles
(not pedestrians/bicycles) present at every frame of the window. Supporters
(communication-enabled agents, paper section "Identify") are a seeded random choice of up to
``max_comm`` other vehicles present throughout the window and within ``comm_range_m`` of the
ego at ``frame0``.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from cobev.data.recording import Recording


@dataclass(frozen=True)
class WindowConfig:
    """How recordings are cut into scenarios.

    Attributes:
        obs_frames: observed frames per window, ``frame0`` included (paper: 3 s at 10 Hz).
        plan_frames: planned frames after ``frame0`` (paper: 1 s at 10 Hz).
        stride_frames: frames between consecutive ``frame0`` of one recording (default 1 s).
        max_comm: at most this many communication-enabled supporters per scenario.
        comm_range_m: a supporter's box centre is within this distance of the ego's at ``frame0``.
    """

    obs_frames: int = 30
    plan_frames: int = 10
    stride_frames: int = 10
    max_comm: int = 3
    comm_range_m: float = 25.0

    def __post_init__(self) -> None:
        if self.obs_frames < 1 or self.plan_frames < 1 or self.stride_frames < 1:
            raise ValueError(f"WindowConfig frame counts must be >= 1, got {self}")
        if self.max_comm < 0 or not self.comm_range_m >= 0:
            raise ValueError(f"WindowConfig.max_comm and comm_range_m must be >= 0, got {self}")


_WIN = WindowConfig()


@dataclass(frozen=True, eq=False)
class Scenario:
    """One window of one recording, seen from one ego.

    Attributes:
        scene: scene name of the recording.
        recording: recording name within the scene.
        frame0: last observed frame id (t = 0).
        ego: agent index of the ego in the recording.
        ego_id: track id of the ego.
        comm: agent indices of the communication-enabled supporters (sorted by track order).
        comm_ids: their track ids, same order.
        obs_frames: (obs,) int64 frame ids t = -(obs-1)..0.
        plan_frames: (plan,) int64 frame ids t = 1..plan.
    """

    scene: str
    recording: str
    frame0: int
    ego: int
    ego_id: str
    comm: tuple[int, ...]
    comm_ids: tuple[str, ...]
    obs_frames: np.ndarray
    plan_frames: np.ndarray

    @property
    def key(self) -> tuple[str, str, int, str]:
        """(scene, recording, frame0, ego_id): identifies the window in an index file."""
        return (self.scene, self.recording, int(self.frame0), self.ego_id)

    @property
    def frames(self) -> np.ndarray:
        """(obs + plan,) every frame of the window."""
        return np.concatenate([self.obs_frames, self.plan_frames])


def window_frames(frame0: int, cfg: WindowConfig) -> tuple[np.ndarray, np.ndarray]:
    """(obs_frames (obs,), plan_frames (plan,)) of the window ending its observation at frame0."""
    obs = np.arange(frame0 - cfg.obs_frames + 1, frame0 + 1, dtype=np.int64)
    plan = np.arange(frame0 + 1, frame0 + cfg.plan_frames + 1, dtype=np.int64)
    return obs, plan


def window_starts(recording: Recording, cfg: WindowConfig) -> np.ndarray:
    """(W,) int64 every ``frame0`` whose whole window lies inside the recording."""
    f_first, f_last = recording.frame_range
    first = f_first + cfg.obs_frames - 1
    last = f_last - cfg.plan_frames
    if last < first:
        return np.zeros(0, dtype=np.int64)
    return np.arange(first, last + 1, cfg.stride_frames, dtype=np.int64)


def scenario_rng(seed: int, key: tuple, stream: str) -> np.random.Generator:
    """The project's one seeded generator: fixed by a base ``seed``, a scenario ``key`` (e.g.
    ``Scenario.key`` = (scene, recording, frame0, ego_id)) and a ``stream`` name
    (``"supporters"``, ``"twin"``, ``"noise"``, ``"methods"``, ``"ties"``, ...), so each use
    draws its own numbers, independent of order, of subset and of every other stream.

    Uses CRC-32 of the stream and of each key part as text (stable across processes, unlike
    ``hash``) in a ``SeedSequence``.
    """
    words = [int(seed) & 0xFFFFFFFF, zlib.crc32(str(stream).encode())]
    words += [zlib.crc32(str(k).encode()) for k in key]
    return np.random.default_rng(np.random.SeedSequence(words))


def eligible_vehicles(recording: Recording, frame0: int, cfg: WindowConfig) -> np.ndarray:
    """(K,) agent indices of vehicles present at every frame of the window ending at frame0."""
    present = recording.present_throughout(frame0 - cfg.obs_frames + 1, frame0 + cfg.plan_frames)
    return np.flatnonzero(present & ~recording.is_pedestrian)


def supporter_pool(
    recording: Recording, frame0: int, ego: int, cfg: WindowConfig,
    eligible: np.ndarray | None = None,
) -> np.ndarray:
    """(P,) agent indices, ascending, of every vehicle that may support ``ego`` at ``frame0``:
    eligible (present over the whole window, not a pedestrian), not the ego, its box centre
    within ``cfg.comm_range_m`` of the ego's at ``frame0``. ``make_scenario`` draws the
    scenario's supporters from it; the dashboard offers it to switch on.

    Raises:
        ValueError: ``ego`` is not an eligible vehicle.
    """
    if eligible is None:
        eligible = eligible_vehicles(recording, frame0, cfg)
    at = np.flatnonzero(eligible == ego)
    if len(at) == 0:
        raise ValueError(f"track {recording.track_ids[ego]} is not an eligible vehicle at "
                         f"frame {frame0}")
    boxes = recording.boxes_at(frame0)
    pos = np.searchsorted(boxes.agent_index, eligible)  # eligible agents are present at frame0
    xy = boxes.xy[pos]  # Shape: (K, 2)
    near = (np.linalg.norm(xy - xy[int(at[0])], axis=1) <= cfg.comm_range_m) & (eligible != ego)
    return eligible[near]


def make_scenario(
    recording: Recording, frame0: int, ego: int, cfg: WindowConfig, seed: int,
    eligible: np.ndarray | None = None,
) -> Scenario:
    """The scenario of ``ego`` at ``frame0`` with its seeded supporters.

    Raises:
        ValueError: the window leaves the recording or the ego is not an eligible vehicle.
    """
    frame0, ego = int(frame0), int(ego)
    obs, plan = window_frames(frame0, cfg)
    recording.check_frame(int(obs[0]))
    recording.check_frame(int(plan[-1]))
    if eligible is None:
        eligible = eligible_vehicles(recording, frame0, cfg)
    ego_id = str(recording.track_ids[ego])
    if ego not in set(eligible.tolist()):
        raise ValueError(
            f"track {ego_id} of {recording.scene}/{recording.name} is not a vehicle present "
            f"throughout frames {int(obs[0])}..{int(plan[-1])}"
        )
    pool = supporter_pool(recording, frame0, ego, cfg, eligible)
    rng = scenario_rng(seed, (recording.scene, recording.name, frame0, ego_id), "supporters")
    k = min(cfg.max_comm, len(pool))
    comm = np.sort(rng.choice(pool, size=k, replace=False)) if k > 0 else np.zeros(0, np.int64)
    return Scenario(
        scene=recording.scene,
        recording=recording.name,
        frame0=frame0,
        ego=ego,
        ego_id=ego_id,
        comm=tuple(int(c) for c in comm),
        comm_ids=tuple(str(recording.track_ids[c]) for c in comm),
        obs_frames=obs,
        plan_frames=plan,
    )


def make_scenarios(recording: Recording, cfg: WindowConfig = _WIN, seed: int = 0) -> list[Scenario]:
    """Every (window, eligible ego) scenario of a recording, ordered by (frame0, agent index).

    Args:
        recording: the recording.
        cfg: window lengths, stride and supporter choice.
        seed: base seed; each scenario's supporter draw depends only on
            (seed, scene, recording, frame0, ego_id) (``scenario_rng``, stream
            ``"supporters"``), so any subset draws the same supporters.
    """
    out = []
    for frame0 in window_starts(recording, cfg):
        eligible = eligible_vehicles(recording, int(frame0), cfg)
        for ego in eligible:
            out.append(make_scenario(recording, int(frame0), int(ego), cfg, seed, eligible))
    return out
