"""The constant-velocity forecaster: hand-worked boxes, shadows, matching, validation."""

import numpy as np
import pytest

from cobev.classes import BevClass
from cobev.forecast.cv import CvConfig, cast_classes, cv_forecast, estimate_motion, find_blobs

EMP, OCC, SHD, OOR = (int(c) for c in BevClass)
H = W = 160
OFFSETS = np.array([-2, -1, 0])


def _disc() -> np.ndarray:
    """(H, W) bool: cells whose centre is farther than 80 cells (40 m) from the grid centre."""
    r, c = np.mgrid[0:H, 0:W] + 0.5
    return np.hypot(r - H / 2, c - W / 2) > 80


def _frame(boxes) -> np.ndarray:
    """EMPTY in range, OUT_OF_RANGE outside, OCCUPIED on boxes (r0, r1, c0, c1) inclusive."""
    out = np.where(_disc(), np.uint8(OOR), np.uint8(EMP))
    for r0, r1, c0, c1 in boxes:
        out[r0 : r1 + 1, c0 : c1 + 1] = OCC
    return out


def _occupied(mask: np.ndarray) -> set[tuple[int, int]]:
    return {(int(r), int(c)) for r, c in zip(*np.nonzero(mask == OCC), strict=True)}


def _box_cells(r0, r1, c0, c1) -> set[tuple[int, int]]:
    return {(r, c) for r in range(r0, r1 + 1) for c in range(c0, c1 + 1)}


def test_box_moving_one_cell_per_frame_lands_where_it_should():
    # A 2 x 4 box on rows 79-80 (straddling the sensor's row line at 80.0), one column per
    # frame to the right (5 m/s at 0.5 m cells): t = -2, -1, 0 at columns 98, 99, 100 (start).
    obs = np.stack([_frame([(79, 80, 98 + t, 101 + t)]) for t in range(3)])[None]
    fc = cv_forecast(obs, OFFSETS, horizon=5, resolution_m=0.5)[0]
    assert fc.P.shape == (5, 4, H, W) and fc.M.shape == (5, H, W)
    for k in range(1, 6):
        m = fc.M[k - 1]
        assert _occupied(m) == _box_cells(79, 80, 100 + k, 103 + k)
        # Vacated cells and the cells in front are EMPTY; right behind the box it is SHADOW
        # (rows 79-80 lie inside its angular span), and the shadow moved with it.
        assert m[79, 100] == EMP and m[80, 100 + k - 1] == EMP and m[79, 90] == EMP
        assert m[79, 104 + k] == SHD and m[80, 130] == SHD and m[79, 150] == SHD
        assert m[79, 159] == SHD and m[5, 150] == OOR  # 39.75 m: in range; the corner is not
        # Far off the sight line nothing changes.
        assert m[20, 20] == OOR and m[40, 120] == EMP
    np.testing.assert_allclose(fc.P.sum(axis=1), 1.0)
    np.testing.assert_array_equal(fc.P.argmax(axis=1), fc.M)


def test_shadow_of_a_box_worked_by_hand():
    # A 2 x 2 box at rows 79-80, cols 90-91 spans +-1 cell at 10-12 cells in front: at 20
    # cells the span is +-1.8 cells, so rows 79-80 (centres +-0.5) are SHADOW and rows
    # 77 / 82 (centres -2.5 / +2.5) are not.
    occ = np.zeros((H, W), bool)
    occ[79:81, 90:92] = True
    m = cast_classes(occ, _disc(), 2048)
    assert _occupied(m) == _box_cells(79, 80, 90, 91)
    assert m[79, 100] == SHD and m[80, 100] == SHD
    assert m[77, 100] == EMP and m[82, 100] == EMP
    assert m[79, 85] == EMP  # in front of the box
    assert m[79, 70] == EMP  # behind the sensor
    assert (m == SHD).sum() > 0 and m[0, 0] == OOR


def test_ground_truth_vision_inputs_get_no_shadow():
    obs = np.stack([_frame([(79, 80, 98 + t, 101 + t)]) for t in range(3)])[None]
    fc = cv_forecast(obs, OFFSETS, 3, 0.5, CvConfig(cast_shadows=False))[0]
    assert not (fc.M == SHD).any()
    assert _occupied(fc.M[2]) == _box_cells(79, 80, 103, 106)
    assert fc.M[0, 79, 120] == EMP and fc.M[0, 5, 150] == OOR


def test_stationary_scene_persists_the_last_frame():
    obs = np.stack([_frame([(40, 43, 100, 108), (120, 121, 60, 63)])] * 5)[None]
    frame = cast_classes(obs[0, -1] == OCC, obs[0, -1] == OOR, 2048)
    fc = cv_forecast(obs, np.array([-20, -15, -10, -5, 0]), 10, 0.5)[0]
    for k in range(10):
        np.testing.assert_array_equal(fc.M[k], frame)


def test_three_frames_separate_a_queue_that_two_frames_confuse():
    # Two 2 x 4 boxes 5 columns apart, both moving 4 columns per frame. Between the last two
    # frames the rear box's nearest predecessor is the front box (1 column away, as if moving
    # backwards); only the frame before shows both move forward.
    def at(t):
        return _frame([(40, 41, 100 + 4 * t, 103 + 4 * t), (40, 41, 95 + 4 * t, 98 + 4 * t)])

    obs = np.stack([at(-2), at(-1), at(0)])
    blobs = [find_blobs(f) for f in obs]
    motion = estimate_motion(blobs, OFFSETS.astype(float), 0.5, CvConfig())
    np.testing.assert_allclose(motion.velocity, [[0, 4], [0, 4]])
    fc = cv_forecast(obs[None], OFFSETS, 1, 0.5)[0]
    assert _occupied(fc.M[0]) == _box_cells(40, 41, 104, 107) | _box_cells(40, 41, 99, 102)
    # With the last two frames only, the rear box is matched to the front one.
    two = estimate_motion(blobs[1:], OFFSETS[1:].astype(float), 0.5, CvConfig())
    assert two.velocity[:, 1].min() < 0


def test_unmatched_and_too_fast_blobs_stay_put():
    # The box jumps 30 columns in one frame (30 m/s at 0.5 m cells: over the 25 m/s gate);
    # a second box appears from nowhere at t = 0.
    obs = np.stack([_frame([(30, 31, 60, 63)]), _frame([(30, 31, 90, 93), (130, 131, 70, 73)])])
    fc = cv_forecast(obs[None], np.array([-1, 0]), 3, 0.5)[0]
    for k in range(3):
        assert _occupied(fc.M[k]) == _box_cells(30, 31, 90, 93) | _box_cells(130, 131, 70, 73)


def test_turn_rate_follows_the_arc_worked_by_hand():
    # A 2 x 2 blob moves (0, +10) cells over t = -10..-5 (east) and then (-3, +10) over
    # t = -5..0: heading turned by atan2(3, 10) = 0.2915 rad in 5 frames, w = 0.05830
    # rad/frame, |v| = sqrt(109) / 5 = 2.088 cells/frame. Under constant speed and turn rate
    # (midpoint rule) the displacement after k steps is |v| sin(k w / 2) / sin(w / 2) along
    # heading 0.2915 + k w / 2: at k = 10, 2.088 * 0.28735 / 0.029142 = 20.59 cells at
    # 0.5829 rad, i.e. (x, y) = (17.19, 11.34) cells, (row, col) = (-11.34, +17.19) from the
    # centroid (97.5, 80.5) at t = 0.
    obs = np.stack([_frame([(100, 101, 60, 61)]), _frame([(100, 101, 70, 71)]),
                    _frame([(97, 98, 80, 81)])])[None]
    offsets = np.array([-10, -5, 0])
    m = cv_forecast(obs, offsets, 10, 0.5, CvConfig(turn=True))[0].M[9]
    rr, cc = np.nonzero(m == OCC)
    assert len(rr) >= 3
    np.testing.assert_allclose([rr.mean(), cc.mean()], [97.5 - 11.34, 80.5 + 17.19], atol=0.75)
    # Straight constant velocity: (-0.6, 2) cells per frame, (-6, +20) after 10 steps.
    m = cv_forecast(obs, offsets, 10, 0.5)[0].M[9]
    assert _occupied(m) == _box_cells(91, 92, 100, 101)


def test_cv_matches_the_simulator_on_a_car_at_constant_velocity():
    from conftest import _recording_from_tracks

    from cobev.config import SimConfig
    from cobev.sensing import future_observations, observation_sequence

    frames = np.arange(1, 51)
    still = np.tile([1000.0, 1000.0, 0.0, 0.0, 0.0], (50, 1))
    moving = np.stack([990.0 + 0.8 * (frames - 1), np.full(50, 1008.0), np.zeros(50),
                       np.full(50, 8.0), np.zeros(50)], axis=1)
    rec = _recording_from_tracks([
        {"id": 1, "type": "car", "length": 4.5, "width": 1.8, "frames": frames, "state": still},
        {"id": 2, "type": "car", "length": 4.5, "width": 1.8, "frames": frames, "state": moving},
    ])
    sim = SimConfig()
    offsets = np.array([-20, -15, -10, -5, 0])
    obs = observation_sequence(rec, 0, 30 + offsets, sim)
    truth = future_observations(rec, 0, 30, np.arange(31, 41), sim)
    fc = cv_forecast(obs[None], offsets, 10, sim.grid.resolution_m)[0]
    for k in range(10):
        p, t = fc.M[k] == OCC, truth[k] == OCC
        assert (p & t).sum() / (p | t).sum() > 0.75
        ps, ts = fc.M[k] == SHD, truth[k] == SHD
        assert (ps & ts).sum() / (ps | ts).sum() > 0.75


def test_input_validation():
    obs = np.zeros((1, 3, 8, 8), np.uint8)
    with pytest.raises(ValueError, match="frame_offsets"):
        cv_forecast(obs, np.array([-2, -1]), 2, 0.5)
    with pytest.raises(ValueError, match="ascend"):
        cv_forecast(obs, np.array([-1, -2, 0]), 2, 0.5)
    with pytest.raises(ValueError, match="uint8"):
        cv_forecast(obs.astype(float), OFFSETS, 2, 0.5)
    with pytest.raises(ValueError, match="horizon"):
        cv_forecast(obs, OFFSETS, 0, 0.5)
    with pytest.raises(ValueError):
        CvConfig(min_speed_mps=30.0)


def test_a_walker_touching_a_parked_truck_walks_on_and_the_truck_stays():
    # A 5 x 20 truck (rows 100-104, cols 60-79) parked; a 2 x 2 walker on rows 105-106 touching
    # its lower side walks right one column per frame (5 m/s at 0.5 m cells, 10 Hz): cols
    # 62-63, 63-64, 64-65 at t = -2, -1, 0. One blob (the walker's 4 cells hardly move the
    # centroid of 104: below the stationary speed), yet the walker walks on.
    truck = (100, 104, 60, 79)
    obs = np.stack([_frame([truck, (105, 106, 62 + t, 63 + t)]) for t in range(3)])[None]
    assert find_blobs(obs[0, -1]).area.size == 1
    fc = cv_forecast(obs, OFFSETS, horizon=4, resolution_m=0.5)[0]
    for k in range(1, 5):
        # The truck keeps its cells; the walker, both its columns, is k columns on.
        assert _occupied(fc.M[k - 1]) == _box_cells(*truck) | _box_cells(105, 106, 64 + k,
                                                                          65 + k)
    # Without the split the merged blob stands still, walker included.
    still = cv_forecast(obs, OFFSETS, 4, 0.5, CvConfig(split_movers=False))[0]
    assert _occupied(still.M[3]) == _box_cells(*truck) | _box_cells(105, 106, 64, 65)


def test_a_walker_that_joins_a_parked_truck_blob_walks_on_and_the_truck_stays():
    # The walker comes from the left along rows 105-106, two columns per frame (cols 55-56,
    # 57-58, 59-60 at t = -2, -1, 0): a blob of its own until it touches the truck's lower side
    # at t = 0. The merged blob's centroid creeps 0.4 cells left (2 m/s: "moving"); the truck
    # must stay and the walker walk on.
    truck = (100, 104, 60, 79)
    obs = np.stack([_frame([truck, (105, 106, 55 + 2 * t, 56 + 2 * t)]) for t in range(3)])[None]
    assert find_blobs(obs[0, 1]).area.size == 2 and find_blobs(obs[0, 2]).area.size == 1
    fc = cv_forecast(obs, OFFSETS, horizon=3, resolution_m=0.5)[0]
    for k in range(1, 4):
        assert _occupied(fc.M[k - 1]) == _box_cells(*truck) | _box_cells(105, 106, 59 + 2 * k,
                                                                          60 + 2 * k)


def test_cells_that_appear_beside_a_still_blob_without_a_steady_walk_stay_put():
    # The truck again; a 2 x 2 patch at cols 70-71 at t = -1 and 74-75 at t = 0 (a mover's
    # gained and lost cells), but nothing where that walk puts it at t = -2 (cols 66-67): no
    # steady walk, so no mover is split off (a box edge flickering between cells looks so).
    truck = (100, 104, 60, 79)
    frames = [_frame([truck]), _frame([truck, (105, 106, 70, 71)]),
              _frame([truck, (105, 106, 74, 75)])]
    fc = cv_forecast(np.stack(frames)[None], OFFSETS, 3, 0.5)[0]
    assert _occupied(fc.M[2]) == _box_cells(*truck) | _box_cells(105, 106, 74, 75)


def test_a_mover_that_walks_out_of_sight_is_kept_and_walks_on():
    # A 2 x 2 mover on rows 50-51, one column per frame to the right: cols 40-41 at t = -2,
    # 41-42 at t = -1. At t = 0 it would stand on cols 42-43, and those cells are SHADOW (it
    # walked behind something): it is kept there and walks on, cols 42 + k, 43 + k at step k.
    hidden = _frame([])
    hidden[45:57, 42:61] = SHD
    frames = [_frame([(50, 51, 40, 41)]), _frame([(50, 51, 41, 42)]), hidden]
    obs = np.stack(frames)[None]
    fc = cv_forecast(obs, OFFSETS, horizon=4, resolution_m=0.5)[0]
    for k in range(1, 5):
        assert _occupied(fc.M[k - 1]) == _box_cells(50, 51, 42 + k, 43 + k)
    # Without the memory it is forgotten.
    assert not _occupied(cv_forecast(obs, OFFSETS, 4, 0.5, CvConfig(remember_hidden=False))[0].M[3])


def test_a_mover_seen_gone_is_dropped():
    # The same walk, but at t = 0 its cells are seen EMPTY (it is not there): nothing is kept;
    # nor when only a quarter of them (1 of 4 cells) would lie in SHADOW (share 0.5 needed).
    frames = [_frame([(50, 51, 40, 41)]), _frame([(50, 51, 41, 42)]), _frame([])]
    assert not any(_occupied(m) for m in cv_forecast(np.stack(frames)[None], OFFSETS, 4, 0.5)[0].M)
    frames[2][50, 42] = SHD
    assert not any(_occupied(m) for m in cv_forecast(np.stack(frames)[None], OFFSETS, 4, 0.5)[0].M)
    frames[2][51, 42] = SHD  # half of them: kept
    assert _occupied(cv_forecast(np.stack(frames)[None], OFFSETS, 1, 0.5)[0].M[0]) == _box_cells(50, 51, 43, 44)
