"""A data root in either INTERACTION release layout, and the built-in synthetic root.

- v1.0: ``maps/<scene>.osm[_xy]`` + ``recorded_trackfiles/<scene>/vehicle_tracks_NNN.csv``
  (+ ``pedestrian_tracks_NNN.csv``); recordings are named ``"NNN"``.
- v1.2: ``maps/<scene>.osm[_xy]`` + ``train/<scene>_train.csv`` and/or ``val/<scene>_val.csv``;
  recordings are ``"<split>_<case>"``, e.g. ``"train_1"``.

Map coverage rule (:func:`check_map_covers`, applied by :meth:`DataRoot.load`): at least 85% of
a recording's vehicle track points lie on the map's lanelets (grown by 3 m), and no track lies
wholly far outside the map. A v1.0 recording needs its vehicle file: a pedestrian file alone,
a vehicle file that is a directory, a broken link or a symlink loop is an error.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from pathlib import Path

import numpy as np

from cobev.data._csv import check_regular_file
from cobev.data.errors import DataError
from cobev.data.interaction import read_case_ids, read_v10_recording, read_v12_cases
from cobev.data.osm import read_map
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap

SPLITS = ("train", "val")
_TRACKS = re.compile(r"^(?:vehicle|pedestrian)_tracks_(.+)\.csv$")


#: Least share of vehicle track points on the map's lanelets (:func:`check_map_covers`).
MIN_ON_LANE_SHARE = 0.85
#: A track whose every point lies this far outside the map's bounding box is refused.
MAX_TRACK_OFF_MAP_M = 200.0


def check_map_covers(
    recording: Recording, roadmap: RoadMap, min_share: float = MIN_ON_LANE_SHARE,
    track_file: str | Path | None = None, margin_m: float = 50.0,
    max_outside_fraction: float = 0.2,
) -> None:
    """Raise :class:`DataError` if ``roadmap`` is not the map of ``recording``.

    - Lanelet share: at least ``min_share`` of the vehicle track points (every point when there
      are no vehicles) lie on a lanelet grown by ``LANE_MARGIN_M`` (3 m). On the 18 real v1.0
      recordings their own map holds >= 96.8% of the points and every other location's map
      <= 75%, although all six maps sit near (1000, 1000).
    - No track lies wholly more than ``MAX_TRACK_OFF_MAP_M`` outside the map's bounding box
      while others are on it (one car at x = 1e5 among a hundred would pass the share).
    - Bounding box: more than ``max_outside_fraction`` of the points outside the boundaries'
      box grown by ``margin_m`` is refused; a map without lanelets is refused.

    ``track_file`` (the recording's file) is named in the message beside the map.
    """
    import shapely

    x0, y0, x1, y1 = roadmap.bounds
    xy = recording.state[:, :2]  # Shape: (N, 2)
    where = f" ({track_file})" if track_file else ""
    far = (
        (xy[:, 0] < x0 - MAX_TRACK_OFF_MAP_M) | (xy[:, 0] > x1 + MAX_TRACK_OFF_MAP_M)
        | (xy[:, 1] < y0 - MAX_TRACK_OFF_MAP_M) | (xy[:, 1] > y1 + MAX_TRACK_OFF_MAP_M)
    )
    off_tracks = np.bincount(recording.agent_index, weights=~far, minlength=recording.num_agents)
    if (off_tracks == 0).any() and (off_tracks > 0).any():
        a = int(np.argmax(off_tracks == 0))
        _, st = recording.track(a)
        raise DataError(
            f"track {str(recording.track_ids[a])!r} of {recording.scene}/{recording.name}{where} "
            f"lies wholly more than {MAX_TRACK_OFF_MAP_M:g} m outside map {roadmap.name} "
            f"(x {x0:.1f}..{x1:.1f}, y {y0:.1f}..{y1:.1f}); it starts at ({st[0, 0]:g}, "
            f"{st[0, 1]:g})", roadmap.source or None, column="track_id",
        )
    outside = (
        (xy[:, 0] < x0 - margin_m) | (xy[:, 0] > x1 + margin_m)
        | (xy[:, 1] < y0 - margin_m) | (xy[:, 1] > y1 + margin_m)
    )
    frac = float(outside.mean())
    if frac > max_outside_fraction:
        c = xy.mean(axis=0)
        raise DataError(
            f"map {roadmap.name} (x {x0:.1f}..{x1:.1f}, y {y0:.1f}..{y1:.1f}) does not match "
            f"recording {recording.scene}/{recording.name}{where}: {100 * frac:.0f}% of its track "
            f"points (centre {c[0]:.1f}, {c[1]:.1f}) lie more than {margin_m:g} m outside the map",
            roadmap.source or None,
        )
    if not roadmap.lanelets:
        raise DataError(f"map {roadmap.name} has no lanelets, so it cannot be checked against "
                        f"recording {recording.scene}/{recording.name}{where} (and the scenes "
                        "need lanes)", roadmap.source or None, column="lanelet")
    veh = ~recording.is_pedestrian[recording.agent_index]
    pts = xy[veh] if veh.any() else xy
    pts = pts[:: max(1, len(pts) // 20000)]  # Shape: (<= 2 * 20000, 2) an even subsample
    on = shapely.contains_xy(roadmap.lane_area, pts[:, 0], pts[:, 1])
    share = float(on.mean())
    if share < min_share:
        c = pts.mean(axis=0)
        raise DataError(
            f"map {roadmap.name} does not match recording {recording.scene}/{recording.name}"
            f"{where}: only {100 * share:.0f}% of its vehicle track points (centre {c[0]:.1f}, "
            f"{c[1]:.1f}) lie on the map's lanelets, at least {100 * min_share:.0f}% expected; "
            "is it another location's map?", roadmap.source or None, column="lanelet",
        )


def _layout(path: Path) -> str | None:
    if not (path / "maps").is_dir():
        return None
    if (path / "recorded_trackfiles").is_dir():
        return "v1.0"
    if any((path / s).is_dir() for s in SPLITS):
        return "v1.2"
    return None


class DataRoot:
    """An INTERACTION-format data root.

    Attributes:
        path: the root folder.
        layout: ``"v1.0"`` or ``"v1.2"``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise DataError("no such data root folder", self.path)
        layout = _layout(self.path)
        if layout is None:
            subs = sorted(p for p in self.path.iterdir() if p.is_dir() and _layout(p))
            if subs:
                names = ", ".join(f"{p.name} ({_layout(p)})" for p in subs)
                raise DataError(f"not a data root itself, but these subfolders are: {names}; "
                                "pass one of them", self.path)
            raise DataError("not a data root: expected maps/ with recorded_trackfiles/ (v1.0) "
                            "or with train/ and/or val/ (v1.2)", self.path)
        self.layout = layout
        self._cache: dict = {}

    def __repr__(self) -> str:
        return f"DataRoot({str(self.path)!r}, layout={self.layout!r})"

    # ------------------------------------------------------------------ listing
    def _v12_files(self) -> dict[str, dict[str, Path]]:
        out: dict[str, dict[str, Path]] = {}
        for split in SPLITS:
            for f in sorted((self.path / split).glob(f"*_{split}.csv")):
                out.setdefault(f.name[: -len(split) - 5], {})[split] = f
        return out

    def scenes(self) -> list[str]:
        """Sorted scene names that have track files."""
        if self.layout == "v1.2":
            return sorted(self._v12_files())
        base = self.path / "recorded_trackfiles"
        return sorted(d.name for d in base.iterdir()
                      if d.is_dir() and any(_TRACKS.match(f.name) for f in d.iterdir()))

    def require_scenes(self) -> list[str]:
        """The scenes, or a :class:`DataError` when there are none (naming unreadable entries,
        such as a scene folder that is a broken link or a symlink loop)."""
        scenes = self.scenes()
        if not scenes:
            where = self.path / ("recorded_trackfiles" if self.layout == "v1.0" else "")
            odd = (sorted(p.name for p in where.iterdir() if not p.is_dir())
                   if self.layout == "v1.0" else [])
            raise DataError("data root has no scenes: no track files under "
                            + ("recorded_trackfiles/<scene>/" if self.layout == "v1.0"
                               else "train/ or val/")
                            + (f"; unreadable entries (broken links, loops, files): {odd}"
                               if odd else ""), self.path, column="scenes")
        return scenes

    def _check_scene(self, scene: str) -> None:
        if scene not in self.scenes():
            raise DataError(f"unknown scene {scene!r}; available: {self.scenes()}", self.path)

    def recordings(self, scene: str) -> list[str]:
        """Recording names of ``scene``: ``"000"`` (v1.0) or ``"train_1"`` (v1.2)."""
        self._check_scene(scene)
        if self.layout == "v1.0":
            folder = self.path / "recorded_trackfiles" / scene
            names = {m.group(1) for f in folder.iterdir() if (m := _TRACKS.match(f.name))}
            return sorted(names)
        out = []
        for split, f in self._v12_files()[scene].items():
            key = ("cases", f)
            if key not in self._cache:
                self._cache[key] = read_case_ids(f)
            out += [f"{split}_{c}" for c in self._cache[key]]
        return out

    def track_files(self, scene: str, recording: str) -> list[Path]:
        """The CSV file(s) that hold ``recording``."""
        if recording not in self.recordings(scene):
            raise DataError(f"unknown recording {recording!r} of scene {scene!r}; available: "
                            f"{_short(self.recordings(scene))}", self.path)
        if self.layout == "v1.0":
            folder = self.path / "recorded_trackfiles" / scene
            files = [folder / f"{k}_tracks_{recording}.csv" for k in ("vehicle", "pedestrian")]
            return [f for f in files if os.path.lexists(f)]
        return [self._v12_files()[scene][recording.split("_", 1)[0]]]

    # ------------------------------------------------------------------ loading
    def load(
        self, scene: str, recording: str, *, pedestrian_size_m: float = 1.0, check_map: bool = True
    ) -> Recording:
        """Read one recording (validated); with ``check_map``, check the map covers it."""
        files = self.track_files(scene, recording)
        if self.layout == "v1.0":
            folder = self.path / "recorded_trackfiles" / scene
            veh, ped = (folder / f"{k}_tracks_{recording}.csv" for k in ("vehicle", "pedestrian"))
            if not os.path.lexists(veh):
                others = sorted(f.name for f in folder.iterdir()
                                if f.name.endswith(".csv") and not _TRACKS.match(f.name))
                raise DataError(
                    f"recording {recording!r} has no vehicle_tracks_{recording}.csv (a recording "
                    "needs its vehicle file)"
                    + (f"; misnamed files in the folder: {others}" if others else ""), veh)
            check_regular_file(veh, "vehicle track file")
            if os.path.lexists(ped):
                check_regular_file(ped, "pedestrian track file")
            rec = read_v10_recording(veh, ped if os.path.lexists(ped) else None,
                                     scene=scene, name=recording, pedestrian_size_m=pedestrian_size_m)
        else:
            key = ("cases-data", files[0], pedestrian_size_m)
            if key not in self._cache:
                self._cache = {k: v for k, v in self._cache.items() if k[0] != "cases-data"}
                recs = read_v12_cases(files[0], scene=scene, pedestrian_size_m=pedestrian_size_m)
                self._cache[key] = {r.name: r for r in recs}
            rec = self._cache[key][recording]
        if check_map:
            check_map_covers(rec, self.map(scene), track_file=files[0] if files else None)
        return rec

    def map_path(self, scene: str) -> Path:
        """``maps/<scene>.osm_xy`` if present, else ``maps/<scene>.osm``."""
        for ext in (".osm_xy", ".osm"):
            p = self.path / "maps" / f"{scene}{ext}"
            if p.is_file():
                return p
        have = sorted({p.stem for p in (self.path / "maps").glob("*.osm*")})
        raise DataError(f"no map for scene {scene!r} (maps/{scene}.osm_xy or .osm); maps: {have}",
                        self.path / "maps")

    def map(self, scene: str) -> RoadMap:
        """The scene's RoadMap (read once per DataRoot)."""
        key = ("map", scene)
        if key not in self._cache:
            self._cache[key] = read_map(self.map_path(scene))
        return self._cache[key]


def _short(names: list[str], n: int = 20) -> str:
    return str(names[:n]) + (f" ... ({len(names)} in all)" if len(names) > n else "")


def synthetic_cache_dir() -> Path:
    """Where the built-in synthetic root lives: ``$COBEV_CACHE/synthetic-v2`` if ``COBEV_CACHE``
    is set, else ``~/.cache/cobev/synthetic-v2``."""
    base = os.environ.get("COBEV_CACHE")
    return (Path(base) if base else Path.home() / ".cache" / "cobev") / "synthetic-v2"


def default_data_root(regenerate: bool = False) -> Path:
    """The built-in synthetic data root, generated (seed 0) on first use.

    The scenes are written into a temporary folder beside the target and renamed into place,
    so a half-written root is never used; if another process wins the race, its root is used.
    A content fingerprint (``cobev.data.stamp``) is written last and checked on every use: a
    root changed since it was generated is regenerated, with a ``DataWarning`` saying so.
    """
    from cobev.data.stamp import check_stamp, write_stamp

    root = synthetic_cache_dir()
    if root.is_dir() and not regenerate:
        # Its content fingerprint (written last) must match: a file changed, removed or added
        # since it was generated regenerates it, with a warning saying so.
        if check_stamp(root, "synthetic-root", "the built-in synthetic root"):
            return root
        regenerate = True
    from cobev.data.synthetic import write_synthetic_root

    root.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root.parent, prefix=f".{root.name}.tmp-"))
    try:
        out = tmp / root.name
        write_synthetic_root(out, seed=0)
        write_stamp(out, "synthetic-root")
        if regenerate and root.exists():
            os.replace(root, tmp / "old")
        try:
            os.rename(out, root)
        except OSError:
            if not root.is_dir():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return root
