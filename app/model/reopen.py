"""An exported scenario read back (the other half of :func:`cobev_app.model.export.scenario_zip`).

What goes in: a data root (folder, or the unpacked ``--data X.zip``) that may hold

- ``scenario.json``: the scenario the user had selected (scene, recording, frame0, ego id), the
  supporters switched on (track ids), the mode, selection rule, extraction strategy, the time
  offset and the added agents in order (track id, kind, origin). It *pins* the root: the
  dashboard lists that one scenario and opens on it (:class:`Pinned`).
- ``augmentation.json``: the added tracks, one ``Augmentation`` or
  ``{"augmentations": [...]}`` (several occluders or pedestrians). The recording on disk holds
  them too (so every ``cobev`` command sees them), but they are *added agents*, not data: the
  dashboard strips them from the loaded recording (:func:`without_tracks`) and places them
  again as draggable agents, so an added occluder never becomes a supporter candidate or an ego.

What comes out: the base recording and the placed agents (:func:`split_exported`), the same
objects the exporting session held, so every mode decides the same.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cobev.data import DataError, Recording
from cobev.data.bounds import LIMITS
from cobev.data.names import id_problem, shown_id
from cobev.pipeline import MODES
from cobev.planning import EXTRACTION_STRATEGIES, SELECTION_RULES
from cobev.scenarios.augment import Augmentation
from cobev_app.model.edits import placed_from_augmentation
from cobev_app.model.state import T_MAX, T_MIN, Placed

#: ``scenario.json``'s ``format`` tag and version.
SCENARIO_FORMAT = "cobev-scenario"
SCENARIO_VERSION = 1


@dataclass(frozen=True)
class Pinned:
    """What ``scenario.json`` pins.

    Attributes:
        scene, recording, frame0, ego_id: the scenario's identity.
        comm_ids: track ids of the supporters switched on.
        mode, selection, extraction: the fusion mode, selection rule and extraction strategy.
        t: time offset from frame0 (frames).
        placed: (track_id, kind, origin) of each added agent, in the session's order.
    """

    scene: str
    recording: str
    frame0: int
    ego_id: str
    comm_ids: tuple[str, ...] = ()
    mode: str = "uncertainty"
    selection: str = "more_concerned"
    extraction: str = "min"
    t: int = 0
    placed: tuple[tuple[str, str, str], ...] = ()

    @property
    def key(self) -> tuple[str, str, int, str]:
        return (self.scene, self.recording, int(self.frame0), self.ego_id)


def read_pinned(root: str | Path) -> Pinned | None:
    """``<root>/scenario.json`` as a :class:`Pinned` (None when the root has none).

    Raises:
        DataError: not JSON, or a field missing, of the wrong type, out of range, an unknown
            mode or rule, or an id that is not an id (named).
    """
    path = Path(root) / "scenario.json"
    if not path.is_file():
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise DataError(f"not a readable scenario file ({exc})", path) from None
    if not isinstance(doc, dict):
        raise DataError("not a scenario file: expected a JSON object", path)

    def field(name, kind, default=None, required=False):
        if name not in doc:
            if required:
                raise DataError(f"field {name!r} is missing", path, column=name)
            return default
        value = doc[name]
        if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
            raise DataError(f"field {name!r} must be {getattr(kind, '__name__', kind)}, got "
                            f"{value!r}", path, column=name)
        return value

    def track_id(value, name):
        problem = id_problem(value)
        if problem is not None:
            raise DataError(f"{name} {shown_id(value)} {problem}", path, column=name)
        return value

    def one_of(name, default, known):
        value = field(name, str, default)
        if value not in known:
            raise DataError(f"field {name!r} is {shown_id(value)}, not one of "
                            f"{', '.join(known)}", path, column=name)
        return value

    def whole(name, low, high, default=None):
        value = int(field(name, int, default, required=default is None))
        if not low <= value <= high:
            raise DataError(f"field {name!r} is {value}, outside {low}..{high}", path,
                            column=name)
        return value

    placed, seen = [], set()
    for i, row in enumerate(field("placed", list, [])):
        if (not isinstance(row, dict) or not isinstance(row.get("track_id"), str)
                or row.get("kind") not in ("occluder", "pedestrian")):
            raise DataError(f"placed agent {i} needs a track_id and a kind (occluder or "
                            "pedestrian)", path, column="placed")
        tid = track_id(row["track_id"], "placed track_id")
        origin = row.get("origin", "manual")
        if origin not in ("manual", "adversarial"):
            raise DataError(f"placed agent {tid}: origin must be manual or adversarial",
                            path, column="placed")
        if tid in seen:
            raise DataError(f"placed agent {tid} is listed twice", path, column="placed")
        seen.add(tid)
        placed.append((tid, row["kind"], origin))
    comm = field("comm_ids", list, [])
    if not all(isinstance(c, str) for c in comm):
        raise DataError("field 'comm_ids' must list track ids (strings)", path, column="comm_ids")
    ego = track_id(field("ego_id", str, required=True), "ego_id")
    for c in comm:
        track_id(c, "comm_ids")
    if ego in comm:
        raise DataError(f"the ego {ego} is listed as its own communicator", path,
                        column="comm_ids")
    return Pinned(
        scene=field("scene", str, required=True),
        recording=field("recording", str, required=True),
        frame0=whole("frame0", 0, LIMITS.max_frame),
        ego_id=ego,
        comm_ids=tuple(comm),
        mode=one_of("mode", "uncertainty", MODES),
        selection=one_of("selection", "more_concerned", tuple(SELECTION_RULES)),
        extraction=one_of("extraction", "min", tuple(EXTRACTION_STRATEGIES)),
        t=whole("t", T_MIN, T_MAX, 0),
        placed=tuple(placed),
    )


def read_augmentations(root: str | Path) -> list[Augmentation]:
    """The augmentations of ``<root>/augmentation.json`` (empty when there is none).

    Raises:
        DataError: a file that is not an augmentation (its message names the file).
    """
    path = Path(root) / "augmentation.json"
    if not path.is_file():
        return []
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        items = doc["augmentations"] if isinstance(doc, dict) and "augmentations" in doc else [doc]
        return [Augmentation.from_dict(d) for d in items]
    except (OSError, UnicodeDecodeError, ValueError, TypeError, KeyError) as exc:
        raise DataError(f"not a readable augmentation file ({exc})", path) from None


def added_ids(augs: list[Augmentation]) -> set[str]:
    """Track ids the augmentations added (occluders and pedestrians)."""
    return {t for a in augs for t in (a.occluder_id, a.pedestrian_id) if t is not None}


def without_tracks(recording: Recording, ids: set[str]) -> Recording:
    """``recording`` without the tracks ``ids`` (the others keep their order); itself when it
    holds none of them."""
    drop = np.isin(recording.track_ids, sorted(ids))
    if not drop.any():
        return recording
    keep = np.flatnonzero(~drop)
    rows = np.isin(recording.agent_index, keep)
    new = np.full(recording.num_agents, -1, np.int64)
    new[keep] = np.arange(len(keep))
    return Recording(
        recording.scene, recording.name, recording.track_ids[keep],
        recording.agent_types[keep], recording.length[keep], recording.width[keep],
        recording.is_pedestrian[keep], recording.frame_ids[rows].copy(),
        new[recording.agent_index[rows]], recording.state[rows].copy(),
    )


def split_exported(
    recording: Recording, augs: list[Augmentation], pinned: Pinned | None = None
) -> tuple[Recording, tuple[Placed, ...]]:
    """(base recording, placed agents) of a recording that holds ``augs``' tracks: the tracks
    are stripped and become placed agents again, in ``pinned``'s order and with its origins
    (an agent ``pinned`` does not list comes last, origin from the augmentation's kind)."""
    ids = added_ids(augs) & set(recording.track_ids.tolist())
    if not ids:
        return recording, ()
    placed: list[Placed] = []
    for aug in augs:
        origin = "adversarial" if aug.kind == "adversarial" else "manual"
        placed += [p for p in placed_from_augmentation(aug, origin) if p.track_id in ids]
    if pinned is not None and pinned.placed:
        order = {tid: i for i, (tid, _, _) in enumerate(pinned.placed)}
        origins = {tid: origin for tid, _, origin in pinned.placed}
        placed.sort(key=lambda p: order.get(p.track_id, len(order)))
        placed = [Placed(p.kind, p.track_id, p.frames, p.poses, p.size,
                         origins.get(p.track_id, p.origin)) for p in placed]
    return without_tracks(recording, ids), tuple(placed)
