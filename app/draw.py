"""Turn a session's :class:`~app.session.FrameView` and pipeline result into layer drawings.

Drawing only: colours, subsampling, raster styling. Each call passes a content key to
``Layers.changed`` so unchanged layers are not re-sent (a time scrub re-sends only the boxes,
rays and shadow masks; forecasts only when the forecast step changes).
"""

from __future__ import annotations

import numpy as np

from app.layers import COMM_PALETTE, ROLE_COLORS, Layers, class_rgba, scalar_rgba
from cobev.classes import BevClass

#: Draw every n-th lidar ray (720 per sensor is more than the eye needs).
RAY_STRIDE = 8
#: Nearest-neighbour upsampling of rasters so cells stay crisp in the browser.
UPSAMPLE = 2


def sensor_color(i: int) -> tuple[int, int, int]:
    """Colour of sensor ``i`` (0 = ego, then the supporters)."""
    return ROLE_COLORS["ego"] if i == 0 else COMM_PALETTE[(i - 1) % len(COMM_PALETTE)]


def _up(img: np.ndarray) -> np.ndarray:
    return np.repeat(np.repeat(img, UPSAMPLE, axis=0), UPSAMPLE, axis=1) if UPSAMPLE > 1 else img


def frame(layers: Layers, view, session) -> None:
    """Boxes, rays and shadow masks at the view's frame."""
    sensors = view.sensors
    colors = np.array([ROLE_COLORS[r] for r in view.roles], dtype=np.uint8).reshape(-1, 3)
    for i, a in enumerate(sensors[1:], start=1):  # each supporter in its own colour
        colors[view.agent_index == a] = sensor_color(i)
    layers.draw_agents(view.xy, view.yaw, view.length, view.width, colors, view.unseen)

    rng = session.base_settings.sim.lidar.range_m
    segs, cols = [], []
    for i, scan in enumerate(view.scans):
        if scan is None:
            continue
        end = scan.endpoints(rng)[::RAY_STRIDE]
        start = np.broadcast_to(scan.sensor_pose[:2], end.shape)
        segs.append(np.stack([start, end], axis=1))
        cols.append(sensor_color(i))
    layers.draw_rays(segs, cols)

    grid = session.base_settings.sim.grid
    size = (grid.size[0] * grid.resolution_m, grid.size[1] * grid.resolution_m)
    imgs, poses = [], []
    for i, ob in enumerate(view.observations):
        if ob is None:
            continue
        c = sensor_color(i)
        imgs.append(_up(class_rgba(ob.classes, {BevClass.SHADOW: (*c, 90)})))
        poses.append(ob.grid_pose)
    layers.draw_rasters("shadow", imgs, poses, size)


def forecast_step(t: int, horizon: int) -> int:
    """0-based forecast step shown at time offset ``t`` (step 1 while observing)."""
    return int(np.clip(t, 1, horizon)) - 1


def result(layers: Layers, res, session, t: int) -> None:
    """Forecasts and SDF at the step for ``t``, and the candidates coloured by fused score."""
    grid = session.base_settings.sim.grid
    size = (grid.size[0] * grid.resolution_m, grid.size[1] * grid.resolution_m)
    agents = (res.scenario.ego, *res.scenario.comm)
    horizon = res.forecasts[agents[0]].forecast.horizon
    k = forecast_step(t, horizon)
    if layers.changed("forecast", (res, k)):
        imgs, poses = [], []
        for i, a in enumerate(agents):
            af = res.forecasts[a]
            c = sensor_color(i)
            imgs.append(
                _up(
                    class_rgba(
                        af.forecast.M[k],
                        {BevClass.OCCUPIED: (200, 30, 30, 170), BevClass.SHADOW: (*c, 60)},
                    )
                )
            )
            poses.append(af.pose)
        layers.draw_rasters("forecast", imgs, poses, size)
    if layers.changed("sdf", (res, k)):
        af = res.forecasts[agents[0]]
        d_max = session.base_settings.d_max_m
        layers.draw_rasters(
            "sdf", [_up(scalar_rgba(af.sdf[k], -d_max / 4, d_max, alpha=110))], [af.pose], size
        )
    if layers.changed("candidates", res):
        ego_xy = res.forecasts[agents[0]].pose[:2]
        layers.draw_candidates(
            res.candidates_world,
            res.scores,
            res.colliding,
            res.ranking[:10],
            int(res.ranking[0]),
            ego_xy,
        )
