"""Placement edits of a session (mixed into :class:`app.session.Session`): add an occluder or a
pedestrian, move or remove one, or generate an adversarial pair. Each pushes a new
``EditState``; none touches the base recording."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from app.state import EditState, Placed
from cobev.geometry import se2_matrix, transform_poses
from cobev.scenarios.augment import Augmentation


def placed_from_augmentation(aug: Augmentation, origin: str = "adversarial") -> tuple[Placed, ...]:
    """The occluder and pedestrian of an augmentation as placed agents (draggable)."""
    out = []
    if aug.occluder_id is not None:
        out.append(
            Placed(
                "occluder",
                aug.occluder_id,
                aug.occluder_frames,
                aug.occluder_state[:, :3],
                aug.occluder_size,
                origin,
            )
        )
    if aug.pedestrian_id is not None:
        s = aug.pedestrian_size_m
        out.append(
            Placed(
                "pedestrian",
                aug.pedestrian_id,
                aug.pedestrian_frames,
                aug.pedestrian_state[:, :3],
                (s, s),
                origin,
            )
        )
    return tuple(out)


class EditsMixin:
    """Needs ``state``, ``scenario0``, ``base``, ``recording``, ``roadmap``, ``catalog``,
    ``base_settings`` and ``_push`` (see ``Session``)."""

    def _next_id(self, prefix: str) -> str:
        """The smallest ``<prefix><n>`` not yet a track id of the edited recording."""
        have = set(self.recording.track_ids.tolist())
        n = 1
        while f"{prefix}{n}" in have:
            n += 1
        return f"{prefix}{n}"

    def add_occluder(self, pose: np.ndarray | None = None, size=(10.0, 2.5)) -> Placed:
        """A parked truck over the whole window, by default 8 m ahead and 4 m left of the ego."""
        sc = self.scenario0
        if pose is None:
            ego = self.base.state_at(sc.ego, sc.frame0)[:3]
            pose = transform_poses(se2_matrix(*ego), np.array([8.0, 4.0, 0.0]))
        frames = sc.frames
        p = Placed(
            "occluder",
            self._next_id("A"),
            frames,
            np.tile(np.asarray(pose, float), (len(frames), 1)),
            (float(size[0]), float(size[1])),
        )
        self._push(replace(self.state, placed=self.state.placed + (p,)))
        return p

    def add_pedestrian(self, pose: np.ndarray | None = None, speed_mps: float = 1.4) -> Placed:
        """A pedestrian walking across the ego's path, by default reaching it at t = 1 s."""
        sc = self.scenario0
        ego = self.base.state_at(sc.ego, sc.frame0)
        speed = float(np.hypot(ego[3], ego[4]))
        if pose is None:
            local = np.array([max(speed * 1.0, 3.0), 1.4 * 1.0, -np.pi / 2])
            pose = transform_poses(se2_matrix(*ego[:3]), local)
        frames = sc.frames
        dt = (frames - sc.plan_frames[-1]) * 0.1
        heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
        xy = np.asarray(pose[:2]) + dt[:, None] * speed_mps * heading
        poses = np.concatenate([xy, np.full((len(frames), 1), pose[2])], axis=1)
        p = Placed("pedestrian", self._next_id("PA"), frames, poses, (1.0, 1.0))
        self._push(replace(self.state, placed=self.state.placed + (p,)))
        return p

    def move_placed(
        self, index: int, x: float, y: float, yaw: float, gesture: bool = False
    ) -> Placed:
        """Move a placed agent so that its pose at frame0 is (x, y, yaw), world frame.

        ``gesture``: part of one drag; the moves of a drag share one undo entry.
        """
        placed = list(self.state.placed)
        placed[index] = placed[index].moved(self.scenario0.frame0, np.array([x, y, yaw], float))
        tag = f"move:{placed[index].track_id}" if gesture else None
        self._push(replace(self.state, placed=tuple(placed)), tag=tag)
        return placed[index]

    def remove_placed(self, index: int) -> EditState:
        placed = list(self.state.placed)
        placed.pop(index)
        return self._push(replace(self.state, placed=tuple(placed)))

    def generate_adversarial(self, seed: int = 0) -> Augmentation:
        """An adversarial occluder + pedestrian for the ego (``generate_augmentation``)."""
        from cobev.scenarios.adversary import generate_augmentation

        sc = self.scenario0
        aug = generate_augmentation(
            self.recording,
            self.roadmap,
            sc.ego_id,
            sc.frame0,
            seed=seed,
            sim_cfg=self.base_settings.sim,
            wcfg=self.catalog.window,
        )
        new = placed_from_augmentation(aug)
        self._push(replace(self.state, placed=self.state.placed + tuple(new)))
        return aug

    def augmentations(self) -> list[Augmentation]:
        """The placed agents as augmentations of the base recording (for export)."""
        sc = self.scenario0
        return [p.augmentation(sc.ego_id, sc.frame0) for p in self.state.placed]
