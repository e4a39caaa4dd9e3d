"""Read Lanelet2 OSM maps (``.osm`` lat/lon and ``.osm_xy`` local metres) into a RoadMap.

- ``.osm_xy``: root ``<osm_xy>``, ``<node id x y/>`` already in track metres.
- ``.osm``: root ``<osm>``, ``<node id lat lon/>``; local (x, y) = UTM zone 31 (central meridian
  3 deg E, WGS84) of (lat, lon) minus UTM(0, 0) = (166021.443, 0), as lanelet2's
  ``UtmProjector(Origin(0, 0))`` (continuous across the equator: no false northing).
- Every way with >= 2 nodes becomes a :class:`LaneBoundary` (``type``/``subtype`` tags) unless
  tagged ``cobev:boundary=no`` (a helper way that :mod:`cobev.data.writer` emits for lanelet
  borders and keep-out outlines that are not boundaries of their own).
- ``type=lanelet`` relations -> :class:`Lanelet`. ``left`` is kept as in the data; ``right`` is
  reversed where it runs against ``left`` (INTERACTION maps often store it so), so that
  ``left[0]`` and ``right[0]`` are the near ends and ``Lanelet.polygon`` is a simple outline.
  A lanelet whose left or right way is missing is skipped with a :class:`DataWarning`.
- ``type=multipolygon`` relations (keep-out areas): their ``outer`` ways chained end to end
  into rings, each an open (P, 2) outline (closing vertex not repeated).

Broken XML, a node without coordinates, a non-numeric or out-of-range coordinate (|x|, |y| <=
1e6 m, |lat| <= 90, |lon| <= 180) or a way that references a missing node raise
:class:`DataError` naming the file, line and attribute. Expat expands no external entity and
refuses every entity declaration (entity bombs, external entities) with the line.
"""

from __future__ import annotations

import warnings
import xml.parsers.expat
from pathlib import Path

import numpy as np

from cobev.data.errors import DataError, DataWarning
from cobev.data.roadmap import LaneBoundary, Lanelet, RoadMap

# WGS84 and UTM constants.
_A = 6378137.0
_F = 1.0 / 298.257223563
_K0 = 0.9996
_E0 = 500000.0
#: UTM zone 31 easting of (lat 0, lon 0), subtracted to give the dataset's local frame.
UTM_ORIGIN_EASTING = 166021.443
HIDDEN_TAG = ("cobev:boundary", "no")
#: Largest accepted |coordinate| per node attribute (metres for x/y, degrees for lat/lon).
_COORD_LIMITS = {"x": 1.0e6, "y": 1.0e6, "lat": 90.0, "lon": 180.0}


def utm_from_latlon(lat_deg: np.ndarray, lon_deg: np.ndarray, lon0_deg: float = 3.0) -> np.ndarray:
    """Transverse Mercator (UTM scale) by Krueger's series to n^4 (sub-millimetre in a zone).

    Args:
        lat_deg, lon_deg: (N,) WGS84 degrees.
        lon0_deg: central meridian (zone 31: 3 deg E).

    Returns:
        (N, 2) (easting incl. 500 km false easting, northing without false northing), metres.
    """
    n = _F / (2.0 - _F)
    big_a = _A / (1.0 + n) * (1.0 + n**2 / 4.0 + n**4 / 64.0)
    alpha = (
        n / 2 - 2 * n**2 / 3 + 5 * n**3 / 16 + 41 * n**4 / 180,
        13 * n**2 / 48 - 3 * n**3 / 5 + 557 * n**4 / 1440,
        61 * n**3 / 240 - 103 * n**4 / 140,
        49561 * n**4 / 161280,
    )
    phi = np.radians(np.asarray(lat_deg, dtype=np.float64))
    lam = np.radians(np.asarray(lon_deg, dtype=np.float64) - lon0_deg)
    c = 2.0 * np.sqrt(n) / (1.0 + n)
    t = np.sinh(np.arctanh(np.sin(phi)) - c * np.arctanh(c * np.sin(phi)))
    xi = np.arctan2(t, np.cos(lam))
    eta = np.arctanh(np.sin(lam) / np.sqrt(1.0 + t**2))
    east, north = eta.copy(), xi.copy()
    for j, a in enumerate(alpha, start=1):
        east += a * np.cos(2 * j * xi) * np.sinh(2 * j * eta)
        north += a * np.sin(2 * j * xi) * np.cosh(2 * j * eta)
    return np.stack([_E0 + _K0 * big_a * east, _K0 * big_a * north], axis=-1)


def local_from_latlon(lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    """(N, 2) dataset-local metres: UTM zone 31 minus UTM(0, 0)."""
    xy = utm_from_latlon(lat_deg, lon_deg)
    xy[:, 0] -= UTM_ORIGIN_EASTING
    return xy


def _parse(path: Path) -> tuple[str, list]:
    """(root tag, [(line, tag, attrs, parent_index)]) for every element, via expat."""
    elements: list = []
    stack: list[int] = []
    parser = xml.parsers.expat.ParserCreate()

    def start(tag, attrs):
        elements.append((parser.CurrentLineNumber, tag, attrs, stack[-1] if stack else -1))
        stack.append(len(elements) - 1)

    def end(tag):
        stack.pop()

    def entity(name, *_args):
        raise DataError(f"the map declares an XML entity ({name!r}); entities are refused "
                        "(entity bombs, external files)", path, parser.CurrentLineNumber)

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.EntityDeclHandler = entity
    parser.SetParamEntityParsing(xml.parsers.expat.XML_PARAM_ENTITY_PARSING_NEVER)
    data = path.read_bytes()
    if not data.strip():
        raise DataError("map file is empty", path, 1)
    try:
        parser.Parse(data, True)
    except xml.parsers.expat.ExpatError as exc:
        raise DataError(f"broken XML: {xml.parsers.expat.ErrorString(exc.code)} "
                        f"(column {exc.offset + 1})", path, exc.lineno) from None
    return elements[0][1], elements


def _float(attrs: dict, key: str, path: Path, line: int) -> float:
    if key not in attrs:
        raise DataError("node has no such attribute", path, line, key)
    try:
        value = float(attrs[key])
    except ValueError:
        raise DataError(f"{attrs[key]!r} is not a number", path, line, key) from None
    if not np.isfinite(value):
        raise DataError(f"{attrs[key]!r} is not finite", path, line, key)
    limit = _COORD_LIMITS[key]
    if abs(value) > limit:
        raise DataError(f"{attrs[key]!r} is outside the accepted range -{limit:g}..{limit:g}",
                        path, line, key)
    return value


def _chain(ways: list[np.ndarray]) -> list[np.ndarray]:
    """Join polylines end to end into rings (nearest free endpoint first)."""
    rings, todo = [], [w for w in ways if len(w) >= 2]
    while todo:
        ring = [todo.pop(0)]
        while todo:
            end = ring[-1][-1]
            d = [min(np.linalg.norm(w[0] - end), np.linalg.norm(w[-1] - end)) for w in todo]
            k = int(np.argmin(d))
            if d[k] > 1e-6 and np.linalg.norm(ring[0][0] - end) <= 1e-6:
                break  # the ring closed; the rest is another ring
            w = todo.pop(k)
            ring.append((w if np.linalg.norm(w[0] - end) <= np.linalg.norm(w[-1] - end) else w[::-1])[1:])
        pts = np.concatenate(ring, axis=0)
        if len(pts) > 2 and np.array_equal(pts[0], pts[-1]):
            pts = pts[:-1]
        rings.append(pts)
    return rings


def orient_right(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """``right`` reversed where its far end is nearer ``left[0]`` than its near end."""
    same = np.linalg.norm(left[0] - right[0]) + np.linalg.norm(left[-1] - right[-1])
    flip = np.linalg.norm(left[0] - right[-1]) + np.linalg.norm(left[-1] - right[0])
    return right[::-1].copy() if flip < same else right


def read_map(path: str | Path) -> RoadMap:
    """Read a ``.osm_xy`` or ``.osm`` Lanelet2 map (format by root element) into a RoadMap."""
    path = Path(path)
    if not path.is_file():
        raise DataError("no such map file", path)
    root, elements = _parse(path)
    if root not in ("osm", "osm_xy"):
        raise DataError(f"root element is <{root}>, expected <osm> or <osm_xy>", path, elements[0][0])
    keys = ("x", "y") if root == "osm_xy" else ("lat", "lon")
    node_ids, coords = [], []
    ways: dict[str, dict] = {}
    rels: dict[str, dict] = {}
    owner: dict[int, dict] = {}
    for i, (line, tag, attrs, parent) in enumerate(elements):
        if tag == "node" and parent == 0:
            if "id" not in attrs:
                raise DataError("node has no id", path, line, "id")
            node_ids.append(attrs["id"])
            coords.append((_float(attrs, keys[0], path, line), _float(attrs, keys[1], path, line)))
        elif tag in ("way", "relation") and parent == 0:
            if "id" not in attrs:
                raise DataError(f"{tag} has no id", path, line, "id")
            item = {"line": line, "refs": [], "tags": {}, "members": []}
            (ways if tag == "way" else rels)[attrs["id"]] = owner[i] = item
        elif parent in owner:
            item = owner[parent]
            if tag == "nd":
                item["refs"].append((attrs.get("ref", ""), line))
            elif tag == "tag":
                item["tags"][attrs.get("k", "")] = attrs.get("v", "")
            elif tag == "member":
                item["members"].append((attrs.get("type", ""), attrs.get("ref", ""), attrs.get("role", "")))
    xy = np.asarray(coords, dtype=np.float64).reshape(-1, 2)
    if root == "osm":
        xy = local_from_latlon(xy[:, 0], xy[:, 1])
    index = {nid: k for k, nid in enumerate(node_ids)}
    points: dict[str, np.ndarray] = {}
    boundaries = []
    for wid, w in ways.items():
        try:
            idx = [index[r] for r, _ in w["refs"]]
        except KeyError:
            ref, line = next((r, ln) for r, ln in w["refs"] if r not in index)
            raise DataError(f"way {wid} references missing node {ref!r}", path, line, "ref") from None
        pts = xy[idx] if idx else np.zeros((0, 2))
        points[wid] = pts
        if len(pts) >= 2 and (w["tags"].get(HIDDEN_TAG[0]) != HIDDEN_TAG[1]):
            boundaries.append(LaneBoundary(wid, w["tags"].get("type", ""), w["tags"].get("subtype", ""), pts))
    lanelets, keepout = [], []
    for rid, r in rels.items():
        kind = r["tags"].get("type", "")
        if kind == "lanelet":
            role = {ro: ref for t, ref, ro in r["members"] if t == "way"}
            left, right = points.get(role.get("left", "")), points.get(role.get("right", ""))
            if left is None or right is None or len(left) < 2 or len(right) < 2:
                warnings.warn(f"{path}: line {r['line']}: lanelet {rid} lacks a left or right way "
                              "with >= 2 nodes; skipped", DataWarning, stacklevel=2)
                continue
            lanelets.append(Lanelet(rid, r["tags"].get("subtype", ""), left, orient_right(left, right)))
        elif kind == "multipolygon":
            outer = [points[ref] for t, ref, ro in r["members"] if t == "way" and ro == "outer" and ref in points]
            keepout.extend(_chain(outer))
    if not boundaries:
        raise DataError("map has no ways with two or more nodes", path, column="way")
    return RoadMap(path.stem, tuple(boundaries), tuple(lanelets), tuple(keepout), str(path))
