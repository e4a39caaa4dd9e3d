"""Scores that resolve contact: with a perfect raster, every pose whose box overlaps an agent scores
below every pose with more than 0.78 m of clearance (cobev.planning.extract, Contact); the
cell-centre reading of Eq. (6) cannot tell a collision from a near miss."""

from __future__ import annotations

import numpy as np
import shapely

from cobev.classes import BevClass
from cobev.config import GridConfig
from cobev.forecast import ground_truth_forecast
from cobev.geometry import box_corners
from cobev.planning import extract_scores, sdf
from cobev.sensing.raster import rasterise_boxes

GRID = GridConfig(size=(80, 80), resolution_m=0.5)
EGO = (4.5, 1.8)


def _scene(rng, n=1500):
    """A 1 m pedestrian at a random sub-cell pose, its perfect raster, and ego poses around it."""
    ped = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-0.25, 0.25), rng.uniform(0, np.pi)])
    classes = np.zeros(GRID.size, np.uint8)
    rasterise_boxes(classes, GRID, ped[None], np.array([1.0]), np.array([1.0]), np.zeros(3))
    fc = ground_truth_forecast(classes[None])
    d = sdf(fc.M == BevClass.OCCUPIED, GRID.resolution_m, 10.0)
    poses = np.stack([rng.uniform(-4.5, 4.5, n), rng.uniform(-3.5, 3.5, n),
                      rng.uniform(-np.pi, np.pi, n)], axis=1)
    ped_poly = shapely.Polygon(box_corners(ped[:2], ped[2], 1.0, 1.0))
    boxes = [shapely.Polygon(box_corners(p[:2], p[2], *EGO)) for p in poses]
    clearance = shapely.distance(np.array(boxes), ped_poly)
    overlap = shapely.intersects(np.array(boxes), ped_poly)
    return fc, d, poses[:, None, :], clearance, overlap


def _scores(fc, d, poses, strategy):
    return extract_scores(fc, d, poses, GRID, *EGO, strategy).C[:, 0]


def test_collisions_rank_below_every_pose_with_clearance():
    rng = np.random.default_rng(7)
    for _ in range(6):
        fc, d, poses, clearance, overlap = _scene(rng)
        c = _scores(fc, d, poses, "min")
        assert overlap.sum() > 100 and (clearance > 0.78).sum() > 100
        assert c[overlap].max() < c[clearance > 0.78].min()
        # Occupied centres lie inside the pedestrian: the score is at least the true clearance
        # less half a cell, and at most 0.78 m (the raster's bound) more than that.
        free = ~overlap
        assert np.all(c[free] >= clearance[free] - 0.25 - 1e-5)
        assert np.all(c[free] <= clearance[free] + 0.78 - 0.25 + 1e-5)
        assert np.all(c[overlap] < 0.78 - 0.25)


def test_the_cell_centre_reading_does_not_resolve_contact():
    # The defect the exact reading removes: colliding poses that score above free ones.
    rng = np.random.default_rng(7)
    fc, d, poses, clearance, overlap = _scene(rng)
    c = _scores(fc, d, poses, "min_cells")
    assert c[overlap].max() > c[(clearance > 0.5) & (clearance < 1.0)].min()
    assert (c[overlap] > 0).sum() > 0.1 * overlap.sum()
