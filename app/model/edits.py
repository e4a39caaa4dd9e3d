"""Placement edits of an opened scenario (:class:`Placements`, ``Session.placements``): add an
occluder or a pedestrian, move or remove one, or generate an adversarial pair. Each returns a
new ``EditState`` (the session pushes it on its undo stack); none touches the base recording."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from cobev.geometry import se2_matrix, transform_poses
from cobev.scenarios.augment import Augmentation
from cobev.scenarios.collisions import obb_overlap
from cobev_app.model.state import EditState, Placed

#: Spawn offsets tried in the ego's frame (x ahead, y left, metres), nearest first: the first
#: one whose box (inflated by ``SPAWN_GAP_M``) overlaps no agent at frame0 is used.
SPAWN_OFFSETS = tuple(
    (float(x), float(y)) for x in (8.0, 20.0, 32.0, -6.0) for y in (4.5, -4.5, 10.0, -10.0)
)
SPAWN_GAP_M = 1.5


def free_spawn(boxes, ego_pose, size, offsets=SPAWN_OFFSETS, gap_m: float = SPAWN_GAP_M):
    """The first pose (world x, y, yaw = the ego's heading) at one of ``offsets`` (ego frame)
    where a ``size`` = (length, width) box plus ``gap_m`` all round overlaps none of ``boxes``
    (an ``AgentBoxes``); None when every offset is taken."""
    local = np.array([[x, y, 0.0] for x, y in offsets])
    poses = transform_poses(se2_matrix(*ego_pose), local)  # Shape: (O, 3)
    if len(boxes.xy) == 0:
        return poses[0]
    hit = obb_overlap(
        poses[:, None, :2], poses[:, None, 2], size[0] + 2 * gap_m, size[1] + 2 * gap_m,
        boxes.xy[None], boxes.yaw[None], boxes.length[None], boxes.width[None],
    )  # Shape: (O, K)
    free = np.flatnonzero(~hit.any(axis=1))
    return poses[free[0]] if len(free) else None


#: Why a re-simulated check fails, as the end of a sentence (``AugmentationError.constraint``
#: ``check:<name>``).
_CHECK_WORDS = {
    "pedestrian_unseen_by_target": "the ego's lidar would still see the pedestrian",
    "pedestrian_collides": "none of the ego's plans would run into the pedestrian",
    "spawn_clear": "the pedestrian would start inside another road user",
    "occluder_clear_of_target": "the truck would touch the ego",
    "occluder_on_drivable_area": "the truck would leave the road",
    "occluder_clear_all_frames": "the truck would run into another road user",
    "avoidable": "no plan of the ego could avoid the pedestrian",
    "pedestrian_seen_by_supporter": "no supporter would see the pedestrian, so talking could "
                                    "not help",
}
#: What no placement keeps (``geometry:<test>``), as the end of a sentence.
_GEOMETRY_WORDS = {
    "walking_speed": "the pedestrian at a plausible walking speed",
    "hidden": "the pedestrian hidden from the ego for the whole 3 s it observes",
    "drivable": "the truck on the road",
    "clearance": "the truck and the pedestrian clear of every other road user",
}


def no_augmentation_sentence(exc: Exception) -> str:
    """One sentence for the user saying why no adversarial occluder + pedestrian fits, from
    what the generator's error names (``AugmentationError.constraint`` and ``numbers``)."""
    kind = getattr(exc, "constraint", None) or ""
    num = getattr(exc, "numbers", {}) or {}
    head = "No adversarial augmentation fits this scenario"
    if kind == "ego_leaves":
        return f"{head}: the ego leaves the recording before its 4 s window ends."
    if kind == "ego_too_slow":
        return (f"{head}: the ego drives {num.get('speed_mps', 0.0):.1f} m/s at t = 0, below "
                f"{num.get('min_speed_mps', 0.0):.1f} m/s, so it has no path ahead to hide a "
                "pedestrian on.")
    if kind == "two_supporters":
        return f"{head}: blinding a supporter too needs two supporters in range."
    if kind.startswith("geometry:"):
        what = _GEOMETRY_WORDS.get(kind.split(":", 1)[1], "the occluder and pedestrian apart")
        n = int(num.get("placements", 0))
        return f"{head}: none of the {n} placements tried keeps {what}."
    if kind.startswith("check:"):
        why = _CHECK_WORDS.get(kind.split(":", 1)[1], "a required check fails")
        n, k = int(num.get("placements", 0)), int(num.get("tried", 0))
        return (f"{head}: {n} placements fit geometrically, but re-simulated, {why} in all {k} "
                "tried.")
    return f"{head}: the ego is not a vehicle present over the whole window."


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


class Placements:
    """The placement edits of one opened scenario, as pure functions of the edit state.

    Each method takes the session's current ``EditState`` (and, where a placement must avoid
    the agents already there, its edited recording) and returns the new state with what it
    placed; the caller (``Session``) pushes the state on its undo stack.

    Args:
        base: the scenario's recording as opened, without placed agents.
        roadmap: its map (the generator keeps the truck on the road).
        scenario0: the scenario as opened (ego, window, seeded supporters).
        window: the catalog's window config (the generator's supporter range).
        sim: the simulator config the generator re-simulates with.
    """

    def __init__(self, base, roadmap, scenario0, window, sim) -> None:
        self.base = base
        self.roadmap = roadmap
        self.scenario0 = scenario0
        self.window = window
        self.sim = sim

    @staticmethod
    def next_id(recording, prefix: str) -> str:
        """The smallest ``<prefix><n>`` not yet a track id of ``recording``."""
        have = set(recording.track_ids.tolist())
        n = 1
        while f"{prefix}{n}" in have:
            n += 1
        return f"{prefix}{n}"

    def _spawn(self, recording, size) -> np.ndarray:
        sc = self.scenario0
        ego = self.base.state_at(sc.ego, sc.frame0)[:3]
        pose = free_spawn(recording.boxes_at(int(sc.frame0)), ego, size)
        if pose is None:
            raise ValueError("no free spot near the ego to add an agent: move or remove one")
        return pose

    def add_occluder(
        self, state: EditState, recording, pose: np.ndarray | None = None, size=(10.0, 2.5)
    ) -> tuple[EditState, Placed]:
        """A parked truck over the whole window, by default at the first free spot of
        ``SPAWN_OFFSETS`` (8 m ahead and 4 m left of the ego when that is free)."""
        sc = self.scenario0
        if pose is None:
            pose = self._spawn(recording, size)
        frames = sc.frames
        p = Placed(
            "occluder",
            self.next_id(recording, "A"),
            frames,
            np.tile(np.asarray(pose, float), (len(frames), 1)),
            (float(size[0]), float(size[1])),
        )
        return replace(state, placed=state.placed + (p,)), p

    def add_pedestrian(
        self, state: EditState, recording, pose: np.ndarray | None = None,
        speed_mps: float = 1.4,
    ) -> tuple[EditState, Placed]:
        """A pedestrian walking across the ego's path from its left, by default 1.4 m left of
        it at t = 1 s, where the ego would be after 1 s (or farther ahead when another agent
        stands at its frame0 spot)."""
        sc = self.scenario0
        ego = self.base.state_at(sc.ego, sc.frame0)
        speed = float(np.hypot(ego[3], ego[4]))
        if pose is None:
            xs = max(speed * 1.0, 3.0) + 3.0 * np.arange(8)
            # Free spot for its frame0 position (1 s before t = 1 s, speed_mps farther left).
            start = free_spawn(
                recording.boxes_at(int(sc.frame0)),
                ego[:3],
                (1.0, 1.0),
                offsets=[(float(x), 1.4 + speed_mps) for x in xs],
            )
            if start is None:
                raise ValueError("no free spot near the ego to add a pedestrian")
            local0 = se2_matrix(*ego[:3])
            x_local = float(np.linalg.solve(local0, [start[0], start[1], 1.0])[0])
            pose = transform_poses(local0, np.array([x_local, 1.4, -np.pi / 2]))
        frames = sc.frames
        dt = (frames - sc.plan_frames[-1]) * 0.1
        heading = np.array([np.cos(pose[2]), np.sin(pose[2])])
        xy = np.asarray(pose[:2]) + dt[:, None] * speed_mps * heading
        poses = np.concatenate([xy, np.full((len(frames), 1), pose[2])], axis=1)
        p = Placed("pedestrian", self.next_id(recording, "PA"), frames, poses, (1.0, 1.0))
        return replace(state, placed=state.placed + (p,)), p

    def move(
        self, state: EditState, index: int, x: float, y: float, yaw: float
    ) -> tuple[EditState, Placed]:
        """Placed agent ``index`` moved so that its pose at frame0 is (x, y, yaw), world frame
        (the whole track rigidly, ``Placed.moved``)."""
        placed = list(state.placed)
        placed[index] = placed[index].moved(self.scenario0.frame0, np.array([x, y, yaw], float))
        return replace(state, placed=tuple(placed)), placed[index]

    @staticmethod
    def remove(state: EditState, index: int) -> EditState:
        placed = list(state.placed)
        placed.pop(index)
        return replace(state, placed=tuple(placed))

    def adversarial(
        self, state: EditState, recording, scenario, seed: int = 0
    ) -> tuple[EditState, Augmentation]:
        """An adversarial occluder + pedestrian for the ego (``generate_augmentation``), on
        ``recording`` (the session's: placed agents are obstacles to it) with ``scenario``'s
        communicators (the session's, switched on: base agents only) as the supporters that
        must see the pedestrian (the generator used to draw its own, and could count a placed
        agent as one)."""
        from cobev.scenarios.adversary import generate_augmentation

        aug = generate_augmentation(
            recording,
            self.roadmap,
            scenario.ego_id,
            scenario.frame0,
            seed=seed,
            sim_cfg=self.sim,
            wcfg=self.window,
            scenario=scenario,
        )
        new = placed_from_augmentation(aug)
        return replace(state, placed=state.placed + tuple(new)), aug

    def augmentations(self, state: EditState) -> list[Augmentation]:
        """The placed agents as augmentations of the base recording (for export)."""
        sc = self.scenario0
        return [p.augmentation(sc.ego_id, sc.frame0) for p in state.placed]
