"""A recording: every agent's state at every frame, indexed for fast per-frame queries.

Rows are kept sorted by (frame, agent), so "all agent boxes at frame t" is one slice. A second
permutation sorted by (agent, frame) answers "the track of agent a". Arrays are never modified
after construction; operations that change a recording return a new one.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cobev.data.names import id_problem, shown_id

#: Column order of ``Recording.state``.
STATE_COLUMNS = ("x", "y", "yaw", "vx", "vy")


@dataclass(frozen=True)
class AgentBoxes:
    """The true boxes of the agents present at one frame.

    Attributes:
        agent_index: (K,) int, index into the recording's agent tables.
        xy: (K, 2) float64 world-frame box centres, metres.
        yaw: (K,) float64 headings, radians.
        length: (K,) float64 box extent along the heading, metres.
        width: (K,) float64 box extent across the heading, metres.
        velocity: (K, 2) float64 world-frame velocity, m/s.
    """

    agent_index: np.ndarray
    xy: np.ndarray
    yaw: np.ndarray
    length: np.ndarray
    width: np.ndarray
    velocity: np.ndarray

    def __len__(self) -> int:
        return int(self.agent_index.shape[0])

    def poses(self) -> np.ndarray:
        """(K, 3) poses (x, y, yaw)."""
        return np.concatenate([self.xy, self.yaw[:, None]], axis=1)

    def select(self, mask: np.ndarray) -> AgentBoxes:
        """The boxes where ``mask`` (K,) bool or an index array selects."""
        return AgentBoxes(
            self.agent_index[mask], self.xy[mask], self.yaw[mask], self.length[mask],
            self.width[mask], self.velocity[mask],
        )


@dataclass(frozen=True, eq=False)
class Recording:
    """All tracks of one recording of one scene.

    Attributes:
        scene: scene (map) name, e.g. ``DR_DEU_Roundabout_OF``.
        name: recording name within the scene, e.g. ``000`` (v1.0) or ``train_1`` (v1.2 case).
        track_ids: (A,) str, the dataset's track ids (``"12"``, ``"P3"``).
        agent_types: (A,) str, e.g. ``car``, ``truck``, ``pedestrian/bicycle``.
        length: (A,) float64 metres (pedestrians get the configured square size).
        width: (A,) float64 metres.
        is_pedestrian: (A,) bool, vulnerable road users (pedestrians and bicycles).
        frame_ids: (N,) int64 frame of each row; rows sorted by (frame, agent).
        agent_index: (N,) int64 agent of each row.
        state: (N, 5) float64 rows of (x, y, yaw, vx, vy), world frame.
    """

    scene: str
    name: str
    track_ids: np.ndarray
    agent_types: np.ndarray
    length: np.ndarray
    width: np.ndarray
    is_pedestrian: np.ndarray
    frame_ids: np.ndarray
    agent_index: np.ndarray
    state: np.ndarray
    _frame_ptr: np.ndarray = field(init=False, repr=False)
    _track_order: np.ndarray = field(init=False, repr=False)
    _track_ptr: np.ndarray = field(init=False, repr=False)
    _index_of: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        num_agents = len(self.track_ids)
        n = len(self.frame_ids)
        if n == 0:
            raise ValueError(f"recording {self.scene}/{self.name} has no rows")
        for t in self.track_ids.tolist():
            problem = id_problem(t)
            if problem is not None:
                raise ValueError(f"recording {self.scene}/{self.name}: track id {shown_id(t)} "
                                 f"{problem}")
        for name in ("agent_types", "length", "width", "is_pedestrian"):
            if len(getattr(self, name)) != num_agents:
                raise ValueError(f"Recording.{name} has {len(getattr(self, name))} entries, want {num_agents}")
        if self.agent_index.shape != (n,) or self.state.shape != (n, 5):
            raise ValueError("Recording.agent_index must be (N,) and state (N, 5)")
        order = np.lexsort((self.agent_index, self.frame_ids))
        if not np.all(order == np.arange(n)):
            raise ValueError("Recording rows must be sorted by (frame, agent); use Recording.from_rows")
        key = self.frame_ids * (num_agents + 1) + self.agent_index
        if np.any(np.diff(key) == 0):
            raise ValueError("Recording has duplicate (agent, frame) rows")
        f0, f1 = int(self.frame_ids[0]), int(self.frame_ids[-1])
        ptr = np.searchsorted(self.frame_ids, np.arange(f0, f1 + 2))
        track_order = np.lexsort((self.frame_ids, self.agent_index))
        track_ptr = np.searchsorted(self.agent_index[track_order], np.arange(num_agents + 1))
        for name, value in (
            ("_frame_ptr", ptr),
            ("_track_order", track_order),
            ("_track_ptr", track_ptr),
            ("_index_of", {str(t): i for i, t in enumerate(self.track_ids)}),
        ):
            object.__setattr__(self, name, value)
        for arr in (self.frame_ids, self.agent_index, self.state, self.length, self.width):
            arr.flags.writeable = False

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_rows(
        cls,
        scene: str,
        name: str,
        track_ids: np.ndarray,
        agent_types: np.ndarray,
        length: np.ndarray,
        width: np.ndarray,
        is_pedestrian: np.ndarray,
        frame_ids: np.ndarray,
        agent_index: np.ndarray,
        state: np.ndarray,
    ) -> Recording:
        """Build from rows in any order (they are sorted by (frame, agent) here)."""
        frame_ids = np.asarray(frame_ids, dtype=np.int64)
        agent_index = np.asarray(agent_index, dtype=np.int64)
        order = np.lexsort((agent_index, frame_ids))
        return cls(
            scene=scene,
            name=name,
            track_ids=np.asarray(track_ids, dtype=object).astype(str),
            agent_types=np.asarray(agent_types, dtype=object).astype(str),
            length=np.asarray(length, dtype=np.float64).copy(),
            width=np.asarray(width, dtype=np.float64).copy(),
            is_pedestrian=np.asarray(is_pedestrian, dtype=bool).copy(),
            frame_ids=frame_ids[order],
            agent_index=agent_index[order],
            state=np.asarray(state, dtype=np.float64)[order],
        )

    def with_added_tracks(self, other: Recording) -> Recording:
        """A new recording holding this one's rows plus ``other``'s (track ids must not clash)."""
        clash = set(self.track_ids.tolist()) & set(other.track_ids.tolist())
        if clash:
            raise ValueError(f"track ids already in {self.scene}/{self.name}: {sorted(clash)}")
        a = self.num_agents
        return Recording.from_rows(
            self.scene,
            self.name,
            np.concatenate([self.track_ids, other.track_ids]),
            np.concatenate([self.agent_types, other.agent_types]),
            np.concatenate([self.length, other.length]),
            np.concatenate([self.width, other.width]),
            np.concatenate([self.is_pedestrian, other.is_pedestrian]),
            np.concatenate([self.frame_ids, other.frame_ids]),
            np.concatenate([self.agent_index, other.agent_index + a]),
            np.concatenate([self.state, other.state]),
        )

    # ------------------------------------------------------------------ queries
    @property
    def num_agents(self) -> int:
        return len(self.track_ids)

    @property
    def frame_range(self) -> tuple[int, int]:
        """(first, last) frame id, inclusive."""
        return int(self.frame_ids[0]), int(self.frame_ids[-1])

    @property
    def first_frame(self) -> np.ndarray:
        """(A,) first frame of each agent's track."""
        return self.frame_ids[self._track_order[self._track_ptr[:-1]]]

    @property
    def last_frame(self) -> np.ndarray:
        """(A,) last frame of each agent's track."""
        return self.frame_ids[self._track_order[self._track_ptr[1:] - 1]]

    def index_of(self, track_id: str | int) -> int:
        """Agent index of a track id; raises KeyError naming the recording when unknown."""
        try:
            return self._index_of[str(track_id)]
        except KeyError:
            raise KeyError(
                f"track id {str(track_id)!r} is not in recording {self.scene}/{self.name}"
            ) from None

    def check_frame(self, frame: int) -> None:
        f0, f1 = self.frame_range
        if not f0 <= frame <= f1:
            raise ValueError(
                f"frame {frame} is outside recording {self.scene}/{self.name} (frames {f0}..{f1})"
            )

    def rows_at(self, frame: int) -> slice:
        """Row slice of the agents present at ``frame`` (empty outside the recording)."""
        f0, f1 = self.frame_range
        if frame < f0 or frame > f1:
            return slice(0, 0)
        i = frame - f0
        return slice(int(self._frame_ptr[i]), int(self._frame_ptr[i + 1]))

    def boxes_at(self, frame: int) -> AgentBoxes:
        """True boxes of every agent present at ``frame``."""
        rows = self.rows_at(frame)
        idx = self.agent_index[rows]
        st = self.state[rows]
        return AgentBoxes(idx, st[:, :2], st[:, 2], self.length[idx], self.width[idx], st[:, 3:5])

    def track(self, agent: int) -> tuple[np.ndarray, np.ndarray]:
        """(frames (T,), state (T, 5)) of one agent, in frame order."""
        rows = self._track_order[self._track_ptr[agent] : self._track_ptr[agent + 1]]
        return self.frame_ids[rows], self.state[rows]

    def state_at(self, agent: int, frame: int) -> np.ndarray | None:
        """(5,) state of ``agent`` at ``frame``, or None where it is absent."""
        rows = self.rows_at(frame)
        hit = np.nonzero(self.agent_index[rows] == agent)[0]
        return None if hit.size == 0 else self.state[rows.start + int(hit[0])]

    def window(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dense states over consecutive or arbitrary ``frames`` (F,).

        Returns:
            state: (A, F, 5) float64, NaN where the agent is absent.
            present: (A, F) bool.
        """
        frames = np.asarray(frames, dtype=np.int64)
        out = np.full((self.num_agents, len(frames), 5), np.nan)
        present = np.zeros((self.num_agents, len(frames)), dtype=bool)
        for j, f in enumerate(frames):
            rows = self.rows_at(int(f))
            idx = self.agent_index[rows]
            out[idx, j] = self.state[rows]
            present[idx, j] = True
        return out, present

    def present_throughout(self, frame_first: int, frame_last: int) -> np.ndarray:
        """(A,) bool: agents whose track covers every frame in [frame_first, frame_last]."""
        return (self.first_frame <= frame_first) & (self.last_frame >= frame_last)
