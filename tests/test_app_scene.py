"""A tiny hand-made road scene for the dashboard tests (built in memory, no files).

A straight two-lane road along x (eastbound lane y < 0, westbound y > 0), 60 frames (6 s):

- ``1``: the ego, eastbound at 5 m/s, at (0, -1.75) at frame 40 (the scenario's frame0);
- ``2``: a westbound car 22 m ahead in the other lane, 3 m/s;
- ``3``: a westbound car 12 m ahead in the other lane, 5 m/s (the one an occluder can hide);
- ``4``: a truck parked on the south verge at (10, -6);
- ``P1``: a pedestrian standing right behind the truck, then stepping towards the road.

Helpers here are imported by the other ``test_app*`` / ``test_browser*`` modules; the tests in
this file check the scene is what they assume.
"""

from __future__ import annotations

import socket

import numpy as np

from cobev.data import LaneBoundary, Lanelet, Recording, RoadMap
from cobev.pipeline import PipelineSettings
from cobev_app.model.catalog import Catalog, InMemorySource

FRAMES = np.arange(1, 61)
FRAME0 = 40
SCENE = "TEST_Road"
#: World offset, like INTERACTION coordinates (values near 1000 m).
OX, OY = 1000.0, 1000.0


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _track(x0: float, y0: float, vx: float, vy: float, yaw: float, frames=FRAMES) -> np.ndarray:
    dt = (frames - FRAME0) * 0.1
    st = np.zeros((len(frames), 5))
    st[:, 0] = OX + x0 + vx * dt
    st[:, 1] = OY + y0 + vy * dt
    st[:, 2] = yaw
    st[:, 3], st[:, 4] = vx, vy
    return st


def road_recording() -> Recording:
    tracks = [
        ("1", "car", 4.5, 1.8, _track(0.0, -1.75, 5.0, 0.0, 0.0)),
        ("2", "car", 4.5, 1.8, _track(22.0, 1.75, -3.0, 0.0, np.pi - 1e-9)),
        ("3", "car", 4.5, 1.8, _track(12.0, 1.75, -5.0, 0.0, np.pi - 1e-9)),
        ("4", "truck", 10.0, 2.5, _track(10.0, -6.0, 0.0, 0.0, 0.0)),
    ]
    ped = _track(12.0, -8.2, 0.0, 0.0, np.pi / 2)
    walk = FRAMES > FRAME0
    ped[walk, 1] += 1.2 * (FRAMES[walk] - FRAME0) * 0.1
    ped[walk, 4] = 1.2
    tracks.append(("P1", "pedestrian/bicycle", 1.0, 1.0, ped))
    ids, types, lengths, widths, peds, frames, agents, states = [], [], [], [], [], [], [], []
    for i, (tid, typ, ln, wd, st) in enumerate(tracks):
        ids.append(tid), types.append(typ), lengths.append(ln), widths.append(wd)
        peds.append(typ.startswith("pedestrian"))
        frames.append(FRAMES), agents.append(np.full(len(FRAMES), i)), states.append(st)
    return Recording.from_rows(
        SCENE,
        "000",
        ids,
        types,
        lengths,
        widths,
        peds,
        np.concatenate(frames),
        np.concatenate(agents),
        np.concatenate(states),
    )


def road_map() -> RoadMap:
    xs = np.array([-60.0, 60.0])

    def line(y: float) -> np.ndarray:
        return np.stack([OX + xs, np.full(2, OY + y)], axis=1)

    bounds = (
        LaneBoundary("1", "curbstone", "low", line(-3.5)),
        LaneBoundary("2", "line_thin", "dashed", line(0.0)),
        LaneBoundary("3", "curbstone", "low", line(3.5)),
    )
    lanelets = (
        Lanelet("10", "road", line(0.0), line(-3.5)),
        Lanelet("11", "road", line(0.0)[::-1], line(3.5)[::-1]),
    )
    return RoadMap(SCENE, bounds, lanelets)


def road_catalog() -> Catalog:
    return Catalog([InMemorySource({SCENE: (road_map(), {"000": road_recording()})})])


#: Deterministic settings for tests: the oracle forecaster (true future observations).
TEST_SETTINGS = PipelineSettings(forecaster="oracle")


def ego_entry(catalog: Catalog):
    """The index entry of ego ``1`` at frame0 40."""
    return next(e for e in catalog.entries() if e.ego_id == "1" and e.frame0 == FRAME0)


def test_scene_is_as_described():
    from cobev.sensing import seen_during

    rec = road_recording()
    cat = road_catalog()
    entry = ego_entry(cat)
    assert set(entry.comm_ids) <= {"2", "3", "4"}
    seen = seen_during(
        rec, rec.index_of("1"), np.arange(FRAME0 - 29, FRAME0 + 1), PipelineSettings().sim.lidar
    )
    assert seen[rec.index_of("3")] and seen[rec.index_of("4")]
    assert not seen[rec.index_of("P1")]  # hidden behind the parked truck
