"""Properties of CoBEV-Sim over random scenes: the fast caster equals the brute-force oracle.

Tolerance, stated honestly: ray for ray the hit index is equal and the range agrees to 1e-9
relative, except rays whose answer is ill-conditioned in floating point:
- the ray passes within 1e-6 m of an occluder corner (grazing a corner, or running along an
  edge; a 1e-16 rad difference in the ray direction may then add or drop a hit),
- two boxes are entered at the same range to 1e-9 relative (a touching/overlapping tie),
- the hit lies within 1e-9 relative of ``range_m`` (kept or dropped by the range cut).
The test counts these exceptions and requires them to be rare.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cobev.config import LidarConfig
from cobev.data.recording import AgentBoxes, Recording
from cobev.geometry import box_corners
from cobev.sensing import cast_scan, cast_scan_bruteforce, seen_during, visibility, visible_agents
from cobev.sensing.oracle import edges, occluders, segment_params

coord = st.floats(-30, 30, allow_nan=False)
box_st = st.tuples(coord, coord, st.floats(-4, 4), st.floats(0.3, 8), st.floats(0.3, 3))
scene_st = st.lists(box_st, min_size=0, max_size=10)
pose_st = st.tuples(st.floats(-20, 20), st.floats(-20, 20), st.floats(-7, 7))
lidar_st = st.builds(
    LidarConfig, range_m=st.floats(5, 60), num_rays=st.sampled_from([1, 7, 90, 360, 720, 1001])
)


def _boxes(rows, index) -> AgentBoxes:
    a = np.asarray(rows, dtype=np.float64).reshape(-1, 5)
    return AgentBoxes(
        np.asarray(index, dtype=np.int64),
        a[:, :2],
        a[:, 2],
        a[:, 3],
        a[:, 4],
        np.zeros((len(a), 2)),
    )


def _ill_conditioned(b, pose, lidar, exclude) -> np.ndarray:
    """(R,) bool rays where the exact answer is not decidable to floating-point accuracy."""
    n = lidar.num_rays
    ang = pose[2] + 2 * np.pi * np.arange(n) / n
    d = np.stack([np.cos(ang), np.sin(ang)], axis=-1)  # Shape: (R, 2)
    occ = occluders(b, pose[:2], exclude)
    bad = np.zeros(n, dtype=bool)
    if len(occ) == 0:
        return bad
    corners = box_corners(occ.xy, occ.yaw, occ.length, occ.width).reshape(-1, 2) - pose[:2]
    along = d @ corners.T  # Shape: (R, 4K)
    perp = np.abs(d[:, 0:1] * corners[None, :, 1] - d[:, 1:2] * corners[None, :, 0])
    bad |= np.any((perp < 1e-6) & (along > -1e-6), axis=1)
    a, e = edges(occ)
    t = segment_params(np.broadcast_to(pose[:2], (n, 2)), d, a, e)
    t = np.where(t >= 0, t, np.inf).reshape(n, len(occ), 4).min(axis=2)  # Shape: (R, K)
    ts = np.sort(t, axis=1)
    if len(occ) > 1:
        with np.errstate(invalid="ignore"):  # inf - inf where a ray hits nothing
            bad |= np.isfinite(ts[:, 0]) & (ts[:, 1] - ts[:, 0] <= 1e-9 * ts[:, 1])
    bad |= np.abs(ts[:, 0] - lidar.range_m) <= 1e-9 * lidar.range_m
    return bad


@settings(max_examples=300, deadline=None)
@given(scene=scene_st, pose=pose_st, lidar=lidar_st, data=st.data())
def test_fast_caster_equals_bruteforce(scene, pose, lidar, data):
    k = len(scene)
    index = data.draw(st.permutations(list(range(k)))) if k else []
    b = _boxes(scene, index)
    exclude = data.draw(st.one_of(st.none(), st.integers(0, max(k - 1, 0))))
    pose = np.asarray(pose, dtype=np.float64)
    fast = cast_scan(b, pose, lidar, exclude)
    slow = cast_scan_bruteforce(b, pose, lidar, exclude)
    np.testing.assert_allclose(fast.angles_rad, slow.angles_rad, atol=1e-12)
    same = fast.hit_index == slow.hit_index
    fin = np.isfinite(slow.ranges_m) & same
    close = np.ones(lidar.num_rays, dtype=bool)
    close[fin] = np.abs(fast.ranges_m[fin] - slow.ranges_m[fin]) <= 1e-9 * slow.ranges_m[fin]
    close[~np.isfinite(slow.ranges_m)] = ~np.isfinite(fast.ranges_m[~np.isfinite(slow.ranges_m)])
    wrong = ~(same & close)
    if wrong.any():
        ok = _ill_conditioned(b, pose, lidar, exclude)
        assert np.all(ok[wrong]), (
            f"rays {np.flatnonzero(wrong & ~ok).tolist()} differ: fast "
            f"{fast.hit_index[wrong & ~ok]} {fast.ranges_m[wrong & ~ok]} vs oracle "
            f"{slow.hit_index[wrong & ~ok]} {slow.ranges_m[wrong & ~ok]}"
        )
        # Rays that hit two boxes at the same range (stacked boxes) may name either box; the
        # range must agree there. Only the other ill-conditioned rays are bounded in number.
        tie = wrong & np.isclose(fast.ranges_m, slow.ranges_m, rtol=1e-9, atol=0.0)
        assert (wrong & ~tie).sum() <= max(2, lidar.num_rays // 50)


@settings(max_examples=25, deadline=None)
@given(scene=st.lists(box_st, min_size=1, max_size=12), data=st.data())
def test_batched_visibility_equals_per_sensor(scene, data):
    k = len(scene)
    a = np.asarray(scene, dtype=np.float64)
    state = np.column_stack([a[:, :3], np.zeros((k, 2))])
    rec = Recording.from_rows(
        "P",
        "0",
        [str(i) for i in range(k)],
        ["car"] * k,
        a[:, 3],
        a[:, 4],
        np.zeros(k, bool),
        np.ones(k, dtype=np.int64),
        np.arange(k),
        state,
    )
    lidar = LidarConfig(range_m=35.0, num_rays=360)
    sensors = np.array(data.draw(st.lists(st.integers(0, k - 1), min_size=1, max_size=k)))
    vis = visibility(rec, sensors, 1, lidar)
    boxes = rec.boxes_at(1)
    for i, s in enumerate(sensors):
        want = visible_agents(boxes, boxes.poses()[s], lidar, int(s))
        assert np.flatnonzero(vis[i]).tolist() == want.tolist()
    seen = seen_during(rec, int(sensors[0]), np.array([1]), lidar)
    np.testing.assert_array_equal(seen, vis[0])
