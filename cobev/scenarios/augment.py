"""Augmentations as data (paper section "Augment"): what was added, its parameters, its seed and
the results of the checks. Applying one returns a new recording; the input is never changed.

An augmentation adds up to two tracks over one scenario window: an occluder (a vehicle, by
default a 10 m x 2.5 m truck, track id ``A<n>``, type ``truck``) and a pedestrian (track id
``PA<n>``, type ``pedestrian/bicycle``). Generated ones come from
:func:`cobev.scenarios.adversary.generate_augmentation`; hand-made ones (the dashboard) from
:meth:`Augmentation.manual`; both are the same kind of object and go through the same checks.
"""

from __future__ import annotations

import copy
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from cobev.data.bounds import LIMITS
from cobev.data.names import id_problem, shown_id
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap

PEDESTRIAN_TYPE = "pedestrian/bicycle"
#: Checks that must all be True for an augmentation to count as successful.
REQUIRED_CHECKS = (
    "pedestrian_unseen_by_target",
    "pedestrian_collides",
    "spawn_clear",
    "occluder_clear_of_target",
    "occluder_on_drivable_area",
    "occluder_clear_all_frames",
    "avoidable",
)


class AugmentationError(ValueError):
    """An augmentation request that cannot be met (message names the target and the reason).

    Attributes:
        constraint: which requirement left nothing, when the generator knows (``ego_leaves``,
            ``ego_too_slow``, ``two_supporters``, ``geometry:<test>`` with ``<test>`` one of
            ``walking_speed``, ``hidden``, ``drivable``, ``clearance``, or ``check:<name>``
            with a check of ``REQUIRED_CHECKS`` or ``pedestrian_seen_by_supporter``); None
            otherwise.
        numbers: the figures the message quotes (e.g. ``speed_mps``, ``placements``, ``tried``).
    """

    def __init__(self, message: str, constraint: str | None = None, **numbers: float) -> None:
        super().__init__(message)
        self.constraint = constraint
        self.numbers = dict(numbers)


@dataclass(frozen=True, eq=False)
class Augmentation:
    """Tracks added to a recording around one target's window.

    Attributes:
        target_id: track id of the agent the occluder blinds (the scenario's ego).
        frame0: last observed frame of the target's window.
        occluder_id: track id of the added occluder, or None.
        pedestrian_id: track id of the added pedestrian, or None.
        occluder_frames: (F,) int64 frames of the occluder track.
        occluder_state: (F, 5) float64 world (x, y, yaw, vx, vy) of the occluder.
        occluder_size: (length, width) metres.
        occluder_type: agent type written for the occluder.
        pedestrian_frames: (G,) int64 frames of the pedestrian track.
        pedestrian_state: (G, 5) float64 world (x, y, yaw, vx, vy).
        pedestrian_size_m: square footprint of the pedestrian, metres.
        kind: ``"adversarial"`` (generated) or ``"manual"`` (user-placed).
        parameters: the generator's draws and settings (JSON scalars).
        seed: seed of the generator (None for manual ones).
        attempts: draws tried before this one passed (0 for manual ones).
        checks: check name -> bool or float result (see :func:`check_augmentation`).
    """

    target_id: str
    frame0: int
    occluder_id: str | None
    pedestrian_id: str | None
    occluder_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    occluder_state: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    occluder_size: tuple[float, float] = (10.0, 2.5)
    occluder_type: str = "truck"
    pedestrian_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    pedestrian_state: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    pedestrian_size_m: float = 1.0
    kind: str = "adversarial"
    parameters: dict = field(default_factory=dict)
    seed: int | None = None
    attempts: int = 0
    checks: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        """Every field checked (types, ids, finite numbers, ranges), so an augmentation read
        from a file is refused with the field it got wrong (``ValueError``) before any use."""
        for name in ("target_id", "occluder_id", "pedestrian_id"):
            value = getattr(self, name)
            if value is None and name != "target_id":
                continue
            problem = id_problem(value)
            if problem is not None:
                raise ValueError(f"Augmentation.{name} {shown_id(value)} {problem}")
        if self.occluder_id is not None and self.occluder_id == self.pedestrian_id:
            raise ValueError("Augmentation.occluder_id and pedestrian_id are the same id")
        object.__setattr__(self, "frame0", _whole("frame0", self.frame0, 0, LIMITS.max_frame))
        if self.kind not in ("adversarial", "manual"):
            raise ValueError(f"Augmentation.kind must be 'adversarial' or 'manual', got "
                             f"{str(self.kind)[:40]!r}")
        if not isinstance(self.occluder_type, str) or id_problem(
                self.occluder_type.replace("/", "_").replace(" ", "_")) is not None:
            raise ValueError("Augmentation.occluder_type must be a short word such as 'truck'")
        for name in ("parameters", "checks"):
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"Augmentation.{name} must be a mapping")
        object.__setattr__(self, "attempts", _whole("attempts", self.attempts, 0, 10**9))
        if self.seed is not None:
            object.__setattr__(self, "seed", _whole("seed", self.seed, 0, 2**63 - 1))
        size = np.asarray(self.occluder_size, dtype=object).reshape(-1)
        if len(size) != 2:
            raise ValueError(f"Augmentation.occluder_size must be (length, width), got "
                             f"{len(size)} values")
        length = _finite("occluder_size[0] (length, m)", size[0], 0.1, LIMITS.max_length_m)
        width = _finite("occluder_size[1] (width, m)", size[1], 0.1, LIMITS.max_width_m)
        object.__setattr__(self, "occluder_size", (length, width))
        object.__setattr__(self, "pedestrian_size_m",
                           _finite("pedestrian_size_m", self.pedestrian_size_m, 0.1, 5.0))
        for who in ("occluder", "pedestrian"):
            frames = np.asarray(getattr(self, f"{who}_frames"), dtype=np.float64).reshape(-1)
            if len(frames) and (not np.all(np.isfinite(frames)) or np.any(frames != np.round(frames))
                                or frames.min() < 0 or frames.max() > LIMITS.max_frame):
                raise ValueError(f"Augmentation.{who}_frames must be whole frames in "
                                 f"0..{LIMITS.max_frame}")
            frames = frames.astype(np.int64)
            state = np.asarray(getattr(self, f"{who}_state"), dtype=np.float64).reshape(-1, 5)
            if len(frames) != len(state):
                raise ValueError(f"Augmentation.{who}_frames and {who}_state lengths differ")
            if len(frames) and np.any(np.diff(frames) != 1):
                raise ValueError(f"Augmentation.{who}_frames must be consecutive frames")
            if (getattr(self, f"{who}_id") is None) != (len(frames) == 0):
                raise ValueError(f"Augmentation.{who}_id must be set exactly when it has frames")
            if not np.all(np.isfinite(state)):
                raise ValueError(f"Augmentation.{who}_state holds NaN or inf")
            if len(state) and (np.abs(state[:, :2]).max() > LIMITS.max_abs_xy_m
                               or np.abs(state[:, 3:]).max() > LIMITS.max_abs_speed_mps):
                raise ValueError(f"Augmentation.{who}_state is outside the accepted range "
                                 f"(|x|, |y| <= {LIMITS.max_abs_xy_m:g} m, |v| <= "
                                 f"{LIMITS.max_abs_speed_mps:g} m/s)")
            object.__setattr__(self, f"{who}_frames", frames)
            object.__setattr__(self, f"{who}_state", state)

    @property
    def ok(self) -> bool:
        """All required checks passed (False when unchecked)."""
        return all(bool(self.checks.get(k, False)) for k in REQUIRED_CHECKS)

    def with_checks(self, checks: dict) -> Augmentation:
        """A copy with ``checks`` (a mapping); the rest was validated when this one was made,
        so it is not validated again (a window's re-simulation builds one per placement)."""
        if not isinstance(checks, dict):
            raise ValueError("Augmentation.checks must be a mapping")
        out = copy.copy(self)
        object.__setattr__(out, "checks", dict(checks))
        return out

    # ------------------------------------------------------------------ construction
    @classmethod
    def manual(
        cls,
        target_id: str,
        frame0: int,
        occluder_frames: np.ndarray | None = None,
        occluder_poses: np.ndarray | None = None,
        pedestrian_frames: np.ndarray | None = None,
        pedestrian_poses: np.ndarray | None = None,
        occluder_size: tuple[float, float] = (10.0, 2.5),
        occluder_id: str = "A1",
        pedestrian_id: str = "PA1",
        pedestrian_size_m: float = 1.0,
        dt_s: float = 0.1,
    ) -> Augmentation:
        """A user-placed augmentation: poses (F, 3) = (x, y, yaw) per consecutive frame (F,).

        Velocities are finite differences of the positions. Either part may be left out.
        """
        def track(frames, poses):
            if frames is None or poses is None:
                return np.zeros(0, np.int64), np.zeros((0, 5))
            poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
            vel = np.gradient(poses[:, :2], dt_s, axis=0) if len(poses) > 1 else np.zeros((1, 2))
            return np.asarray(frames, np.int64), np.concatenate([poses, vel], axis=1)

        of, os_ = track(occluder_frames, occluder_poses)
        pf, ps = track(pedestrian_frames, pedestrian_poses)
        return cls(
            target_id=str(target_id), frame0=int(frame0),
            occluder_id=occluder_id if len(of) else None,
            pedestrian_id=pedestrian_id if len(pf) else None,
            occluder_frames=of, occluder_state=os_, occluder_size=occluder_size,
            pedestrian_frames=pf, pedestrian_state=ps, pedestrian_size_m=pedestrian_size_m,
            kind="manual",
        )

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict:
        d = asdict(self)
        for k in ("occluder_frames", "occluder_state", "pedestrian_frames", "pedestrian_state"):
            d[k] = np.asarray(getattr(self, k)).tolist()
        d["occluder_size"] = list(self.occluder_size)
        d["checks"] = {k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
                       for k, v in self.checks.items()}
        d["ok"] = self.ok
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=1)

    @classmethod
    def from_dict(cls, d: dict) -> Augmentation:
        d = {k: v for k, v in d.items() if k != "ok"}
        d["occluder_state"] = np.asarray(d.get("occluder_state", []), dtype=np.float64).reshape(-1, 5)
        d["pedestrian_state"] = np.asarray(d.get("pedestrian_state", []), dtype=np.float64).reshape(-1, 5)
        d["occluder_size"] = tuple(d.get("occluder_size", (10.0, 2.5)))
        return cls(**d)

    @classmethod
    def from_json(cls, text: str) -> Augmentation:
        return cls.from_dict(json.loads(text))


def _finite(name: str, value, low: float, high: float) -> float:
    """``value`` as a float in ``[low, high]``, else a ``ValueError`` naming the field."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.number)):
        raise ValueError(f"Augmentation.{name} must be a number, got {str(value)[:40]!r}")
    v = float(value)
    if not np.isfinite(v) or not low <= v <= high:
        raise ValueError(f"Augmentation.{name} must be a finite number in {low:g}..{high:g}, "
                         f"got {v:g}")
    return v


def _whole(name: str, value, low: int, high: int) -> int:
    """``value`` as an int in ``[low, high]`` (a float must be whole), else a ``ValueError``."""
    v = _finite(name, value, low, high)
    if v != round(v):
        raise ValueError(f"Augmentation.{name} must be a whole number, got {v:g}")
    return int(v)


def added_tracks(recording: Recording, aug: Augmentation) -> Recording | None:
    """The added tracks as a recording of their own (None when the augmentation adds nothing)."""
    ids, types, lengths, widths, peds, frames, agents, states = [], [], [], [], [], [], [], []
    parts = [
        (aug.occluder_id, aug.occluder_type, *aug.occluder_size, False, aug.occluder_frames,
         aug.occluder_state),
        (aug.pedestrian_id, PEDESTRIAN_TYPE, aug.pedestrian_size_m, aug.pedestrian_size_m, True,
         aug.pedestrian_frames, aug.pedestrian_state),
    ]
    for tid, typ, ln, wd, ped, fr, st in parts:
        if tid is None:
            continue
        agents.append(np.full(len(fr), len(ids)))
        ids.append(tid), types.append(typ), lengths.append(ln), widths.append(wd)
        peds.append(ped), frames.append(fr), states.append(st)
    if not ids:
        return None
    return Recording.from_rows(
        recording.scene, recording.name, ids, types, lengths, widths, peds,
        np.concatenate(frames), np.concatenate(agents), np.concatenate(states),
    )


def apply_augmentation(recording: Recording, aug: Augmentation) -> Recording:
    """A new recording: ``recording``'s rows plus the augmentation's tracks (pure).

    Raises:
        AugmentationError: an added track id is already in the recording.
    """
    extra = added_tracks(recording, aug)
    if extra is None:
        return recording
    try:
        return recording.with_added_tracks(extra)
    except ValueError as err:
        raise AugmentationError(f"cannot apply augmentation of target {aug.target_id}: {err}") from None


def free_ids(recording: Recording) -> tuple[str, str]:
    """(occluder id ``A<n>``, pedestrian id ``PA<n>``) with the smallest n not in the recording."""
    have = set(recording.track_ids.tolist())
    n = 1
    while f"A{n}" in have or f"PA{n}" in have:
        n += 1
    return f"A{n}", f"PA{n}"


def write_augmented_root(
    recording: Recording, roadmap: RoadMap, aug: Augmentation, out_dir: str | Path,
    overwrite: bool = False,
) -> Path:
    """Make ``out_dir`` a v1.0 data root holding the augmented recording, the map and
    ``augmentation.json``. Returns the path of ``augmentation.json``.

    Raises:
        FileExistsError: files exist there and ``overwrite`` is False.
    """
    from cobev.data.writer import write_map, write_recording

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    augmented = apply_augmentation(recording, aug)
    json_path = out / "augmentation.json"
    if json_path.exists() and not overwrite:
        raise FileExistsError(f"{json_path} exists (use --force / overwrite=True)")
    write_recording(augmented, out, overwrite=overwrite)
    (out / "maps").mkdir(exist_ok=True)
    write_map(roadmap, out / "maps" / f"{recording.scene}.osm_xy", overwrite=overwrite)
    tmp = json_path.with_suffix(".json.tmp")
    tmp.write_text(aug.to_json())
    tmp.replace(json_path)
    return json_path
