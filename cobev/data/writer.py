"""Write recordings and maps in the INTERACTION v1.0 layout, atomically.

- :func:`write_recording`: ``<root>/recorded_trackfiles/<scene>/vehicle_tracks_<name>.csv`` and,
  when the recording has pedestrians, ``pedestrian_tracks_<name>.csv``, with the dataset's
  verbatim headers. Floats are printed as their shortest exact repr (dataset values come out
  as printed, e.g. ``988.04``), so read -> write -> read gives identical arrays; pass
  ``decimals=3`` to round to the dataset's millimetre precision instead.
- :func:`write_map`: a ``.osm_xy`` file (``<osm_xy>`` root, nodes with x/y) that
  :func:`cobev.data.osm.read_map` reads back into an identical RoadMap: every boundary as a
  way with its ``type``/``subtype`` tags and id, one node per distinct vertex (shared by the
  ways that meet there), each lanelet as a relation on the ways of its borders and each
  keep-out outline as a ``multipolygon`` on one closed way. A lanelet border or keep-out
  outline that is not one of the boundaries gets a helper way tagged ``cobev:boundary=no``.

Every file is written to a temporary file beside its target and moved into place with
``os.replace``; existing files are never overwritten unless ``overwrite=True``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np
import pandas as pd

from cobev.data.interaction import PEDESTRIAN_COLUMNS, VEHICLE_COLUMNS
from cobev.data.names import file_name, inside
from cobev.data.osm import HIDDEN_TAG
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap


def _atomic_write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _refuse(paths: list[Path], overwrite: bool) -> None:
    existing = [str(p) for p in paths if p.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"refusing to overwrite {existing}; pass overwrite=True (--force)")


def _csv_text(table: dict[str, np.ndarray], decimals: int | None) -> str:
    fmt = None if decimals is None else f"%.{decimals}f"
    return pd.DataFrame(table).to_csv(index=False, float_format=fmt, lineterminator="\n")


def recording_paths(root: str | Path, recording: Recording) -> tuple[Path, Path]:
    """(vehicle csv, pedestrian csv) paths of ``recording`` under a v1.0 ``root``; the scene
    and recording names are encoded with :func:`cobev.data.names.file_name` (data, not paths)."""
    scene, name = file_name(recording.scene), file_name(recording.name)
    return (inside(root, "recorded_trackfiles", scene, f"vehicle_tracks_{name}.csv"),
            inside(root, "recorded_trackfiles", scene, f"pedestrian_tracks_{name}.csv"))


def write_recording(
    recording: Recording, root: str | Path, overwrite: bool = False, decimals: int | None = None
) -> tuple[Path, Path | None]:
    """Write ``recording`` into the v1.0 data root ``root`` (created if needed).

    Rows are written per agent (agent-index order) then frame, like the dataset. Pedestrian rows
    (``is_pedestrian``) go to the pedestrian file without psi/length/width; with
    ``overwrite=True`` a stale pedestrian file is removed when there are none.

    Args:
        decimals: None (default) writes every float as its shortest exact repr (``988.04``), so
            reading the file back gives identical arrays; an int (3 is the dataset's precision)
            rounds x, y, vx, vy, psi_rad, length and width to that many places.

    Returns:
        (vehicle csv path, pedestrian csv path or None).

    Raises:
        FileExistsError: a target exists and ``overwrite`` is False.
    """
    veh_path, ped_path = recording_paths(root, recording)
    _refuse([veh_path, ped_path], overwrite)
    rows = np.lexsort((recording.frame_ids, recording.agent_index))  # (agent, frame) order
    agent = recording.agent_index[rows]
    frame = recording.frame_ids[rows]
    st = recording.state[rows]
    ped = recording.is_pedestrian[agent]
    table = {
        "track_id": recording.track_ids[agent], "frame_id": frame, "timestamp_ms": 100 * frame,
        "agent_type": recording.agent_types[agent], "x": st[:, 0], "y": st[:, 1],
        "vx": st[:, 3], "vy": st[:, 4], "psi_rad": st[:, 2],
        "length": recording.length[agent], "width": recording.width[agent],
    }
    veh_table = {k: table[k][~ped] for k in VEHICLE_COLUMNS}
    _atomic_write(veh_path, _csv_text(veh_table, decimals))
    if ped.any():
        ped_table = {k: table[k][ped] for k in PEDESTRIAN_COLUMNS}
        _atomic_write(ped_path, _csv_text(ped_table, decimals))
        return veh_path, ped_path
    if ped_path.exists():
        ped_path.unlink()
    return veh_path, None


def _max_id(ids: set[str]) -> int:
    return max((int(i) for i in ids if i.isdigit()), default=0)


def write_map(roadmap: RoadMap, path: str | Path, overwrite: bool = False) -> Path:
    """Write ``roadmap`` as a ``.osm_xy`` file that :func:`read_map` reads back identically.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
    """
    path = Path(path)
    _refuse([path], overwrite)
    node_of: dict[tuple[float, float], int] = {}
    nodes: list[str] = []
    ways: list[str] = []
    rels: list[str] = []

    def refs(points: np.ndarray, close: bool = False) -> list[str]:
        out = []
        for x, y in np.asarray(points, dtype=np.float64).tolist():
            if (x, y) not in node_of:
                node_of[(x, y)] = len(node_of) + 1
                nodes.append(f'  <node id="{node_of[(x, y)]}" x="{x!r}" y="{y!r}" />\n')
            out.append(f'    <nd ref="{node_of[(x, y)]}" />\n')
        return out + out[:1] if close else out

    def way(way_id: str, points: np.ndarray, tags: dict[str, str], close: bool = False) -> None:
        tag_xml = [f"    <tag k={quoteattr(k)} v={quoteattr(v)} />\n" for k, v in tags.items() if v]
        ways.append(f"  <way id={quoteattr(way_id)}>\n" + "".join(refs(points, close) + tag_xml) + "  </way>\n")

    by_points: dict[bytes, str] = {}
    used = {b.way_id for b in roadmap.boundaries}
    for b in roadmap.boundaries:
        pts = np.ascontiguousarray(b.points, dtype=np.float64)
        way(b.way_id, pts, {"type": b.type, "subtype": b.subtype})
        by_points.setdefault(pts.tobytes(), b.way_id)
        by_points.setdefault(np.ascontiguousarray(pts[::-1]).tobytes(), b.way_id)
    next_way = iter(range(_max_id(used) + 1, 1 << 62))

    def helper_way(points: np.ndarray, close: bool = False) -> str:
        wid = str(next(next_way))
        way(wid, points, {HIDDEN_TAG[0]: HIDDEN_TAG[1]}, close)
        return wid

    def way_for(points: np.ndarray) -> str:
        key = np.ascontiguousarray(points, dtype=np.float64).tobytes()
        if key not in by_points:
            by_points[key] = helper_way(points)
        return by_points[key]

    for ll in roadmap.lanelets:
        left, right = way_for(ll.left), way_for(ll.right)
        rels.append(
            f"  <relation id={quoteattr(ll.lanelet_id)}>\n"
            f'    <member type="way" ref={quoteattr(left)} role="left" />\n'
            f'    <member type="way" ref={quoteattr(right)} role="right" />\n'
            + (f'    <tag k="subtype" v={quoteattr(ll.subtype)} />\n' if ll.subtype else "")
            + '    <tag k="type" v="lanelet" />\n  </relation>\n'
        )
    next_rel = _max_id({ll.lanelet_id for ll in roadmap.lanelets})
    for k, outline in enumerate(roadmap.keepout):
        rid = str(next_rel + 1 + k)
        wid = helper_way(outline, close=True)
        rels.append(
            f"  <relation id={quoteattr(rid)}>\n"
            f'    <member type="way" ref={quoteattr(wid)} role="outer" />\n'
            '    <tag k="subtype" v="keepout" />\n    <tag k="type" v="multipolygon" />\n'
            "  </relation>\n"
        )
    text = "<?xml version=\"1.0\"?>\n<osm_xy>\n" + "".join(nodes + ways + rels) + "</osm_xy>\n"
    _atomic_write(path, text)
    return path
