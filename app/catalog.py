"""What the dashboard can open: data roots (or in-memory scenes) and their scenario index.

A :class:`Catalog` is shared by every client of a server and never changes what it loaded
(recordings and maps are read once and kept). The scenario index ranks every (window, ego) of
every recording by criticality (``Criticality.n_collide_unseen``, the x axis of Figure 4). It is
read from an identify output (``criticality.csv`` in the root, or under ``<root>/identify/``)
when present, else built on the fly by ``cobev.scenarios.identify``, with a progress callback.
"""

from __future__ import annotations

import csv
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from cobev.data import DataRoot, Recording, RoadMap
from cobev.scenarios.identify import identify
from cobev.scenarios.windows import WindowConfig, make_scenarios


@dataclass(frozen=True)
class ScenarioEntry:
    """One row of the index.

    Attributes:
        source: index of the data source in the catalog.
        scene, recording, frame0, ego_id: the scenario's identity.
        comm_ids: its seeded supporters.
        n_collide_unseen: candidates that hit an agent the ego never saw (criticality).
        n_collide: candidates that hit anything.
        augmented: the source holds an augmentation (``augmentation.json``) or the row says so.
    """

    source: int
    scene: str
    recording: str
    frame0: int
    ego_id: str
    comm_ids: tuple[str, ...]
    n_collide_unseen: int
    n_collide: int
    augmented: bool = False

    @property
    def label(self) -> str:
        aug = " [aug]" if self.augmented else ""
        return (
            f"{self.n_collide_unseen:2d} | {self.scene}/{self.recording} f{self.frame0} "
            f"ego {self.ego_id}{aug}"
        )


class InMemorySource:
    """Scenes held in memory (tests, synthetic previews): scene -> (RoadMap, {name: Recording})."""

    def __init__(
        self, scenes: dict[str, tuple[RoadMap, dict[str, Recording]]], name: str = "memory"
    ):
        self._scenes = scenes
        self.name = name
        self.path: Path | None = None

    def scenes(self) -> list[str]:
        return sorted(self._scenes)

    def recordings(self, scene: str) -> list[str]:
        return sorted(self._scenes[scene][1])

    def load(self, scene: str, recording: str) -> Recording:
        return self._scenes[scene][1][recording]

    def map(self, scene: str) -> RoadMap:
        return self._scenes[scene][0]


class Catalog:
    """Data sources, their loaded recordings and maps, and the ranked scenario index.

    Args:
        sources: data root paths, ``DataRoot`` objects or ``InMemorySource`` objects.
        window: how recordings are cut into scenarios.
        seed: supporter draw seed (same as ``cobev identify``).
        results: folders written by ``cobev identify --out`` / ``cobev evaluate --out``
            (``criticality.csv``, ``histogram.png``, ``table.md``), searched before the roots.
    """

    def __init__(
        self, sources, window: WindowConfig | None = None, seed: int = 0, results=()
    ) -> None:
        self.sources = [DataRoot(s) if isinstance(s, (str, Path)) else s for s in sources]
        if not self.sources:
            raise ValueError("the dashboard needs at least one data source")
        self.window = window if window is not None else WindowConfig()
        self.results = [Path(r) for r in results]
        self.seed = seed
        self._lock = threading.RLock()
        self._recordings: dict[tuple[int, str, str], Recording] = {}
        self._maps: dict[tuple[int, str], RoadMap] = {}
        self._entries: list[ScenarioEntry] | None = None
        self.progress = 0.0

    # ------------------------------------------------------------------ data
    def load(self, source: int, scene: str, recording: str) -> Recording:
        key = (source, scene, recording)
        with self._lock:
            if key not in self._recordings:
                self._recordings[key] = self.sources[source].load(scene, recording)
            return self._recordings[key]

    def map(self, source: int, scene: str) -> RoadMap:
        with self._lock:
            if (source, scene) not in self._maps:
                self._maps[(source, scene)] = self.sources[source].map(scene)
            return self._maps[(source, scene)]

    def is_augmented(self, source: int) -> bool:
        path = getattr(self.sources[source], "path", None)
        return path is not None and (Path(path) / "augmentation.json").is_file()

    def output_file(self, name: str) -> Path | None:
        """The first ``name`` in the results folders, then at or under ``identify/`` /
        ``evaluate/`` of each data root."""
        dirs = list(self.results)
        for src in self.sources:
            if getattr(src, "path", None) is not None:
                dirs += [Path(src.path), Path(src.path) / "identify", Path(src.path) / "evaluate"]
        for d in dirs:
            if (d / name).is_file():
                return d / name
        return None

    def index_files(self, source: int) -> list[Path]:
        """Identify outputs covering a source (``criticality.csv`` in a results folder whose rows
        name its scenes, or at or under the root)."""
        path = getattr(self.sources[source], "path", None)
        found = [d / "criticality.csv" for d in self.results if (d / "criticality.csv").is_file()]
        if path is not None:
            found += [
                p
                for p in (
                    Path(path) / "criticality.csv",
                    Path(path) / "identify" / "criticality.csv",
                )
                if p.is_file()
            ]
        scenes = set(self.sources[source].scenes())
        return [f for f in found if scenes & _scenes_in(f)]

    # ------------------------------------------------------------------ index
    @property
    def ready(self) -> bool:
        return self._entries is not None

    def entries(self, progress: Callable[[float], None] | None = None) -> list[ScenarioEntry]:
        """The ranked index (built once; later calls return it at once)."""
        with self._lock:
            if self._entries is None:
                self._entries = self._build(progress)
            return self._entries

    def _build(self, progress: Callable[[float], None] | None) -> list[ScenarioEntry]:
        out: list[ScenarioEntry] = []
        jobs = []
        for i, src in enumerate(self.sources):
            files = self.index_files(i)
            if files:
                out += _read_index(files[0], i, self.is_augmented(i), set(src.scenes()))
            else:
                jobs += [(i, sc, rec) for sc in src.scenes() for rec in src.recordings(sc)]
        for j, (i, scene, rec_name) in enumerate(jobs):
            rec = self.load(i, scene, rec_name)
            for s in make_scenarios(rec, self.window, self.seed):
                c = identify(rec, s)
                out.append(
                    ScenarioEntry(
                        i,
                        scene,
                        rec_name,
                        int(s.frame0),
                        s.ego_id,
                        s.comm_ids,
                        c.n_collide_unseen,
                        c.n_collide,
                        self.is_augmented(i),
                    )
                )
            self.progress = (j + 1) / len(jobs)
            if progress is not None:
                progress(self.progress)
        self.progress = 1.0
        out.sort(
            key=lambda e: (
                -e.n_collide_unseen,
                -e.n_collide,
                e.source,
                e.scene,
                e.recording,
                e.frame0,
                e.ego_id,
            )
        )
        return out

    def filtered(self, scene: str = "all", kind: str = "all") -> list[ScenarioEntry]:
        """Entries of one scene (or all) and kind (``all``, ``original``, ``augmented``)."""
        rows = self.entries()
        if scene != "all":
            rows = [e for e in rows if e.scene == scene]
        if kind != "all":
            rows = [e for e in rows if e.augmented == (kind == "augmented")]
        return rows

    def scene_names(self) -> list[str]:
        return sorted({sc for src in self.sources for sc in src.scenes()})


def _scenes_in(path: Path) -> set[str]:
    with open(path, newline="") as fh:
        return {row.get("scene", "") for row in csv.DictReader(fh)}


def _read_index(path: Path, source: int, augmented: bool, scenes: set[str]) -> list[ScenarioEntry]:
    """Rows of a ``Criticality.to_row`` CSV (``cobev identify`` output) for ``scenes``."""
    out = []
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            if row.get("scene") not in scenes:
                continue
            aug = augmented or str(row.get("augmented", "")).lower() in ("1", "true")
            out.append(
                ScenarioEntry(
                    source,
                    row["scene"],
                    row["recording"],
                    int(row["frame0"]),
                    row["ego_id"],
                    tuple(c for c in row.get("comm_ids", "").split(";") if c),
                    int(row["n_collide_unseen"]),
                    int(row.get("n_collide", 0) or 0),
                    aug,
                )
            )
    return out
