"""Lanelet2 map reader: projection, both formats of every real map, malformed XML."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from cobev.data import DataError, DataWarning, read_map
from cobev.data.osm import UTM_ORIGIN_EASTING, local_from_latlon, utm_from_latlon

SMALL_MAP = """<?xml version="1.0"?>
<osm_xy>
  <node id="1" x="0.0" y="0.0" />
  <node id="2" x="10.0" y="0.0" />
  <node id="3" x="0.0" y="3.5" />
  <node id="4" x="10.0" y="3.5" />
  <node id="5" x="2.0" y="1.0" />
  <node id="6" x="3.0" y="1.0" />
  <node id="7" x="3.0" y="2.0" />
  <way id="10">
    <nd ref="1" />
    <nd ref="2" />
    <tag k="type" v="line_thin" />
    <tag k="subtype" v="solid" />
  </way>
  <way id="11">
    <nd ref="4" />
    <nd ref="3" />
    <tag k="type" v="curbstone" />
  </way>
  <way id="12">
    <nd ref="5" />
    <nd ref="6" />
  </way>
  <way id="13">
    <nd ref="6" />
    <nd ref="7" />
    <nd ref="5" />
  </way>
  <relation id="20">
    <member type="way" ref="11" role="left" />
    <member type="way" ref="10" role="right" />
    <tag k="subtype" v="road" />
    <tag k="type" v="lanelet" />
  </relation>
  <relation id="21">
    <member type="way" ref="13" role="outer" />
    <member type="way" ref="12" role="outer" />
    <tag k="type" v="multipolygon" />
  </relation>
</osm_xy>
"""


def test_utm_origin():
    xy = utm_from_latlon(np.array([0.0]), np.array([0.0]))
    np.testing.assert_allclose(xy[0], [UTM_ORIGIN_EASTING, 0.0], atol=1e-3)
    # One degree of latitude on the central meridian: 0.9996 * meridian arc 110574.389 m.
    np.testing.assert_allclose(utm_from_latlon(np.array([1.0]), np.array([3.0]))[0],
                               [500000.0, 0.9996 * 110574.389], atol=1e-2)
    np.testing.assert_allclose(local_from_latlon(np.array([0.0]), np.array([0.0])), 0.0, atol=1e-3)


def test_every_real_map_in_both_formats(interaction_root):
    maps = sorted((interaction_root / "v1_2/maps").glob("*.osm_xy"))
    assert len(maps) == 12
    for xy_path in [*maps, interaction_root / "DR-v1_0/maps/DR_DEU_Roundabout_OF.osm_xy"]:
        a, b = read_map(xy_path), read_map(xy_path.with_suffix(".osm"))
        assert a.name == b.name and len(a.boundaries) == len(b.boundaries) > 0
        assert len(a.lanelets) == len(b.lanelets) > 0 and len(a.keepout) == len(b.keepout)
        for p, q in zip(a.boundaries, b.boundaries, strict=True):
            assert (p.way_id, p.type, p.subtype) == (q.way_id, q.type, q.subtype)
            assert np.abs(p.points - q.points).max() < 0.01  # < 1 cm for every node
        for p, q in zip(a.lanelets, b.lanelets, strict=True):
            assert np.abs(p.right - q.right).max() < 0.01
        for ll in a.lanelets:  # right oriented like left: near ends first
            near = np.linalg.norm(ll.left[0] - ll.right[0]) + np.linalg.norm(ll.left[-1] - ll.right[-1])
            far = np.linalg.norm(ll.left[0] - ll.right[-1]) + np.linalg.norm(ll.left[-1] - ll.right[0])
            assert near <= far, (xy_path.name, ll.lanelet_id)
        # Outlines are simple polygons, except where a way itself zigzags (5 lanelets of EP0, EP).
        valid = [Polygon(ll.polygon).is_valid for ll in a.lanelets]
        assert sum(valid) >= len(valid) - 3, xy_path.name
        assert not a.drivable_area.is_empty


def test_real_map_tags(interaction_root):
    m = read_map(interaction_root / "DR-v1_0/maps/DR_DEU_Roundabout_OF.osm_xy")
    types = {b.type for b in m.boundaries}
    assert {"curbstone", "line_thin", "virtual"} <= types
    assert {b.subtype for b in m.boundaries if b.type == "curbstone"} == {"low"}
    assert len(m.keepout) == 4 and all(Polygon(k).is_valid for k in m.keepout)
    x0, y0, x1, y1 = m.bounds
    assert 900 < x0 < x1 < 1100 and 900 < y0 < y1 < 1100


def test_small_map_by_hand(tmp_path):
    p = tmp_path / "small.osm_xy"
    p.write_text(SMALL_MAP)
    m = read_map(p)
    assert [b.way_id for b in m.boundaries] == ["10", "11", "12", "13"]
    assert (m.boundaries[0].type, m.boundaries[0].subtype) == ("line_thin", "solid")
    (ll,) = m.lanelets
    np.testing.assert_array_equal(ll.left, [[10.0, 3.5], [0.0, 3.5]])  # as given
    np.testing.assert_array_equal(ll.right, [[10.0, 0.0], [0.0, 0.0]])  # turned to match left
    assert Polygon(ll.polygon).area == pytest.approx(35.0)
    (k,) = m.keepout
    assert len(k) == 3 and Polygon(k).area == pytest.approx(0.5)
    assert m.bounds == (0.0, 0.0, 10.0, 3.5)


@pytest.mark.parametrize(
    ("edit", "pattern"),
    [
        (lambda s: s.replace("</way>", "</wya>", 1), r"line 15.*broken XML"),
        (lambda s: s.replace('x="10.0" y="0.0"', 'x="ten" y="0.0"'), r"line 4, column 'x'.*'ten'"),
        (lambda s: s.replace(' y="3.5" />', " />", 1), r"line 5, column 'y'"),
        (lambda s: s.replace('<nd ref="2" />', '<nd ref="99" />'), r"line 12, column 'ref'.*99"),
        (lambda s: s.replace("osm_xy>", "map>"), r"line 2.*root element"),
        (lambda s: "", r"empty"),
    ],
)
def test_malformed_map(tmp_path, edit, pattern):
    p = tmp_path / "bad.osm_xy"
    p.write_text(edit(SMALL_MAP))
    with pytest.raises(DataError, match=pattern) as info:
        read_map(p)
    assert "bad.osm_xy" in str(info.value)


def test_lanelet_with_missing_way_is_skipped(tmp_path):
    p = tmp_path / "m.osm_xy"
    p.write_text(SMALL_MAP.replace('ref="10" role="right"', 'ref="77" role="right"'))
    with pytest.warns(DataWarning, match="lanelet 20"):
        m = read_map(p)
    assert m.lanelets == ()


def test_missing_map_file(tmp_path):
    with pytest.raises(DataError, match="no such map file"):
        read_map(tmp_path / "nope.osm_xy")
