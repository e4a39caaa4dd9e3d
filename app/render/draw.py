"""Turn a session's :class:`~cobev_app.model.state.FrameView` and pipeline result into layer
drawings.

Drawing only: colours, subsampling, raster styling. Each call passes a content key to
``Layers.changed`` so unchanged layers are not re-sent (a time scrub re-sends only the boxes,
rays and shadow masks; forecasts only when the forecast step changes).

What is drawn by default (the story of a scene at a glance): the ego and its communicators
labelled, agents the ego never saw ringed in magenta, the rays and shadow of the ego and of the
communicators it links to (sparse and faded), and the 64 candidates coloured by fused score with
the top-10 outlined and those of them that collide crossed (the other candidates stay quiet),
the chosen one in blue (its own layer, ``plan``: hiding the candidates keeps it).
"""

from __future__ import annotations

import numpy as np

from cobev.classes import BevClass
from cobev_app.render.style import (
    COMM_PALETTE,
    FORECAST_OCCUPIED_RGBA,
    RECORDED_EGO_COLOR,
    ROLE_COLORS,
    SDF_ALPHA,
    SHADOW_ALPHA,
    SHADOW_EGO_RGBA,
    box_outline_segments,
    class_rgba,
    fade,
    scalar_rgba,
    sdf_range,
)

#: Draw every n-th lidar ray (720 per sensor is more than the eye needs).
RAY_STRIDE = 12
#: How much ray colours are washed towards white.
RAY_FADE = 0.6
#: Nearest-neighbour upsampling of image rasters (the SDF) so cells stay crisp in the browser;
#: a composite of several rasters is sampled in cells this much finer than the grid's.
UPSAMPLE = 2
#: Unseen agents farther than this from the ego are ringed but not labelled.
LABEL_UNSEEN_M = 30.0
#: The candidates outlined (the best of the selected mode) and, where they collide, crossed.
TOP_K = 10


def sensor_color(i: int) -> tuple[int, int, int]:
    """Colour of sensor ``i`` (0 = ego, then the supporters)."""
    return ROLE_COLORS["ego"] if i == 0 else COMM_PALETTE[(i - 1) % len(COMM_PALETTE)]


def _up(img: np.ndarray) -> np.ndarray:
    return np.repeat(np.repeat(img, UPSAMPLE, axis=0), UPSAMPLE, axis=1) if UPSAMPLE > 1 else img


def _grid_size_m(session) -> tuple[float, float]:
    grid = session.base_settings.sim.grid
    return (grid.size[0] * grid.resolution_m, grid.size[1] * grid.resolution_m)


def _composite_res(session) -> float:
    """Cell size of a composite raster: the grid's, ``UPSAMPLE`` times finer."""
    return session.base_settings.sim.grid.resolution_m / UPSAMPLE


def agent_colors(view, session) -> np.ndarray:
    """(K, 3) uint8 box colours of the view's agents: by role, each supporter in its own
    (``Session.color_slot``: fixed for the scenario)."""
    colors = np.array([ROLE_COLORS[r] for r in view.roles], dtype=np.uint8).reshape(-1, 3)
    for a in view.sensors[1:]:
        colors[view.agent_index == a] = sensor_color(session.color_slot(a))
    return colors


def frame(
    layers, view, session, show: set[int] | None = None, attached: frozenset[int] = frozenset()
) -> None:
    """Boxes, rays and shadow masks at the view's frame (each re-sent only when it changed).

    ``show``: sensors whose rays and shadow are drawn (default: all of ``view.sensors``).
    ``attached``: agents whose boxes are drawn under their gizmos instead (the added ones).
    """
    sensors = view.sensors
    show = set(sensors) if show is None else set(show)
    if layers.changed("agents", (view, attached)):
        mask = np.isin(view.agent_index, sorted(attached))
        xy, yaw, length, width = view.xy, view.yaw, view.length, view.width
        colors, unseen = agent_colors(view, session), view.unseen
        if view.recorded_ego is not None:  # the plan plays out; the recorded box, washed out
            i = int(np.flatnonzero(view.agent_index == view.sensors[0])[0])
            xy = np.vstack([view.recorded_ego[None, :2], xy])
            yaw = np.concatenate([[view.recorded_ego[2]], yaw])
            length = np.concatenate([[length[i]], length])
            width = np.concatenate([[width[i]], width])
            colors = np.vstack([np.array([RECORDED_EGO_COLOR], np.uint8), colors])
            unseen, mask = np.concatenate([[False], unseen]), np.concatenate([[False], mask])
        layers.draw_agents(xy, yaw, length, width, colors, unseen, mask)
    if not layers.changed("sensors", (view, frozenset(show))):
        return
    rng = session.base_settings.sim.lidar.range_m
    segs, cols, imgs, poses = [], [], [], []
    for a, scan, ob in zip(sensors, view.scans, view.observations, strict=True):
        if scan is None or a not in show:
            continue
        i = session.color_slot(a)
        end = scan.endpoints(rng)[::RAY_STRIDE]
        start = np.broadcast_to(scan.sensor_pose[:2], end.shape)
        segs.append(np.stack([start, end], axis=1))
        cols.append(fade(sensor_color(i), RAY_FADE))
        imgs.append(class_rgba(ob.classes, {BevClass.SHADOW: shadow_rgba(i)}))
        poses.append(ob.grid_pose)
    layers.draw_rays(segs, cols)
    layers.draw_composite("shadow", imgs, poses, _grid_size_m(session), _composite_res(session))


def shadow_rgba(i: int) -> tuple[int, int, int, int]:
    """Shadow colour of sensor ``i`` (the ego's grey-blue, a supporter's own colour, faint)."""
    return SHADOW_EGO_RGBA if i == 0 else (*sensor_color(i), SHADOW_ALPHA)


def links(layers, view, res, session) -> None:
    """A line from the ego to every supporter it exchanged scores with (the "talk")."""
    where = {int(a): i for i, a in enumerate(view.agent_index)}
    ego = res.scenario.ego
    segs, cols = [], []
    for a in res.links:
        if ego in where and a in where:
            segs.append([view.xy[where[ego]], view.xy[where[a]]])
            cols.append(sensor_color(session.color_slot(a)))
    key = (np.asarray(segs).round(2).tobytes(), tuple(cols))
    if layers.changed("links", key):
        layers.draw_links(np.asarray(segs, dtype=float).reshape(-1, 2, 2), cols)


def labels(layers, view, res, session, selected: int | None = None) -> None:
    """Names of the ego, its communicators (linked or not, with their concern), the added
    agents, the selected agent and the nearby unseen agents."""
    ids = session.recording.track_ids
    where = {int(a): i for i, a in enumerate(view.agent_index)}
    texts, xy, done = [], [], set()

    def put(a: int, text: str) -> None:
        if a in where and a not in done:
            done.add(a)
            texts.append(text)
            xy.append(view.xy[where[a]])

    sc = res.scenario
    if selected is not None:
        put(selected, f"selected: {ids[selected]}")
    put(sc.ego, f"ego {ids[sc.ego]}")
    for a in sc.comm:
        state = "linked" if a in res.links else "not linked"
        w = res.concern.get(a)
        put(a, f"{ids[a]}: {state}" + (f", concern {w:.1f}" if w is not None else ""))
    n_base = session.base.num_agents
    for a in range(n_base, session.recording.num_agents):
        kind = "pedestrian" if session.recording.is_pedestrian[a] else "occluder"
        put(a, f"{ids[a]} (added {kind})")
    if sc.ego in where:
        ego_xy = view.xy[where[sc.ego]]
        for k in np.flatnonzero(view.unseen):
            if np.linalg.norm(view.xy[k] - ego_xy) <= LABEL_UNSEEN_M:
                put(int(view.agent_index[k]), f"{ids[view.agent_index[k]]}: never seen by ego")
    key = (tuple(texts), np.asarray(xy).round(2).tobytes())
    if layers.changed("labels", key):
        layers.draw_labels(texts, np.asarray(xy).reshape(-1, 2))


def forecast_step(t: int, horizon: int) -> int:
    """0-based forecast step shown at time offset ``t`` (step 1 while observing)."""
    return int(np.clip(t, 1, horizon)) - 1


def result(layers, res, session, t: int) -> None:
    """Forecasts and SDF at the step for ``t``, and the candidates coloured by fused score."""
    size = _grid_size_m(session)
    agents = (res.scenario.ego, *res.scenario.comm)
    horizon = res.forecasts[agents[0]].forecast.horizon
    k = forecast_step(t, horizon)
    if layers.visible["forecast"] and layers.changed("forecast", (res, k)):
        imgs, poses = [], []
        for a in agents:
            af = res.forecasts[a]
            c = sensor_color(session.color_slot(a))
            imgs.append(
                class_rgba(
                    af.forecast.M[k],
                    {BevClass.OCCUPIED: FORECAST_OCCUPIED_RGBA, BevClass.SHADOW: (*c, 50)},
                )
            )
            poses.append(af.pose)
        layers.draw_composite("forecast", imgs, poses, size, _composite_res(session))
    if layers.visible["sdf"] and layers.changed("sdf", (res, k)):
        af = res.forecasts[agents[0]]
        lo, hi = sdf_range(session.base_settings.d_max_m)
        layers.draw_rasters(
            "sdf", [_up(scalar_rgba(af.sdf[k], lo, hi, alpha=SDF_ALPHA))], [af.pose], size
        )
    if layers.changed("candidates", res):
        ego_xy = res.forecasts[agents[0]].pose[:2]
        layers.draw_candidates(
            res.candidates_world,
            res.scores,
            res.colliding,
            res.ranking[:TOP_K],
            int(res.ranking[0]),
            ego_xy,
        )


def compare(layers, view, plans) -> None:
    """The compare view (layer ``compare``): ``plans`` (``cobev_app.model.results.ShownPlan``,
    the selected mode's first; None: the view is off) drawn as the second plan's orange ribbon,
    the ego's box on it at the view's time (planning window), and each plan's mode and outcome
    at its end (the first plan is the blue chosen one of the candidates layer)."""
    if not plans:
        if layers.compare:
            layers.draw_compare([], np.zeros(2), None, [], np.zeros((0, 2)))
            layers.changed("compare", None)
        return
    first, second = plans
    res = second.result
    start_xy = res.forecasts[res.scenario.ego].pose[:2]  # the ego at t = 0, as the candidates
    key = (first.result, first.mode, second.result, second.mode, view.t)
    if not layers.changed("compare", key):
        return
    box = None
    if view.t >= 1:
        pose = second.poses[min(view.t, len(second.poses)) - 1]
        i = np.flatnonzero(view.agent_index == view.sensors[0])
        if len(i):
            k = int(i[0])
            box = box_outline_segments(pose[None, :2], pose[None, 2], view.length[k:k + 1],
                                       view.width[k:k + 1])[0]
    texts = [f"{p.label}: {p.outcome}" for p in plans]
    at = np.stack([p.poses[-1, :2] for p in plans])
    if first.decision.candidate == second.decision.candidate:
        texts = [f"{first.label} and {second.label}: the same plan, {first.outcome}"]
        at = at[:1]
    layers.draw_compare([second.poses], start_xy, box, texts, at)
