"""Generate and check adversarial augmentations (paper section "Augment", Figure 2).

Per attempt (all draws from one seeded generator):

1. Conflict: pick a target candidate i and planning step k; the pedestrian stands just ahead
   of that candidate's front bumper at step k, having walked there across the candidate's
   heading from a random side at a random speed (the planning-window track continues that walk).
2. Occluder: among lane-centreline points near the target (the truck drives on road lanelets,
   along their direction), those where a truck box blocks every line of sight from the target's
   sensor at ``frame0`` to the pedestrian's corners, clear of the target and the pedestrian;
   pick one, draw a speed, and drive it along the lane graph over the whole window.
3. Shadow walk: going backwards through the observation frames, keep the pedestrian inside the
   occluder's shadow as seen from the target's pose then (moving to the nearest shadow point
   when it leaves it), never faster than ``pedestrian_max_speed_mps``.
4. Checks (:func:`check_augmentation`): re-simulate with ``cobev.sensing`` and the collision
   test. The first draw whose required checks pass is returned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
import shapely.ops
from shapely.geometry import MultiPoint, Point, Polygon

from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.geometry import box_corners
from cobev.scenarios.augment import (
    REQUIRED_CHECKS,
    Augmentation,
    AugmentationError,
    free_ids,
)
from cobev.scenarios.candidates import CandidateConfig
from cobev.scenarios.checks import check_augmentation, target_scenario
from cobev.scenarios.collisions import obb_overlap
from cobev.scenarios.lanes import along, lane_net, lane_path
from cobev.scenarios.windows import WindowConfig


@dataclass(frozen=True)
class AdversaryConfig:
    """Settings of the adversarial generator.

    Attributes:
        occluder_size_m: (length, width) of the occluder, a truck by default.
        occluder_speed_mps: (min, max) constant speed of the occluder along its lane.
        pedestrian_speed_mps: (min, max) walking/jogging speed into the target's path.
        pedestrian_max_speed_mps: fastest shadow walk during the observation window.
        conflict_steps: (first, last) planning step (1-based) at which the pedestrian is in
            front of the chosen candidate.
        lateral_offsets_m: sideways shifts of the occluder from the lane centreline tried
            (its centre must stay on the drivable area), metres, left positive.
        search_radius_m: lane points within this distance of the target are tried.
        allow_straight: when no lane placement blocks the view, try straight constant-velocity
            crossings of any heading whose centre stays on the drivable area (1 m tolerance).
        approach_deg: the pedestrian crosses the candidate's heading at 90 degrees turned up to
            this much towards the ego (-15 degrees away from it).
        picks_per_attempt: occluder placements and speeds tried per pedestrian draw.
        margin_m: clearance required between boxes at spawn.
        max_attempts: draws tried before giving up.
    """

    occluder_size_m: tuple[float, float] = (10.0, 2.5)
    occluder_speed_mps: tuple[float, float] = (1.0, 6.0)
    pedestrian_speed_mps: tuple[float, float] = (1.0, 3.0)
    pedestrian_max_speed_mps: float = 3.0
    conflict_steps: tuple[int, int] = (6, 10)
    lateral_offsets_m: tuple[float, ...] = (-2.0, -1.5, -1.0, -0.5, 0.0, 0.5, 1.0, 1.5, 2.0)
    search_radius_m: float = 35.0
    allow_straight: bool = True
    approach_deg: float = 60.0
    picks_per_attempt: int = 6
    margin_m: float = 0.2
    max_attempts: int = 40


_SIM = SimConfig()
_CAND = CandidateConfig()
_WIN = WindowConfig()
_ADV = AdversaryConfig()


def _segments_hit_boxes(p0, p1, centre, yaw, hl, hw) -> np.ndarray:
    """(M, S) bool: segment s (p0 (S,2) -> p1 (S,2)) meets box m (centre (M,2), yaw (M,))."""
    from cobev.scenarios.constructive import segments_hit_box

    return segments_hit_box(p0[None], p1[None], centre[:, None], np.asarray(yaw)[:, None], hl, hw)


def _shadow_safe(sensor_xy, box, far_m, r) -> shapely.Geometry:
    """Where a pedestrian centre (clearance r) lies wholly in the shadow of ``box`` (4, 2)."""
    d = box - sensor_xy
    far = sensor_xy + d / np.linalg.norm(d, axis=1, keepdims=True) * far_m
    hull = MultiPoint(np.concatenate([box, far])).convex_hull
    return hull.buffer(-r).difference(Polygon(box).buffer(r))


def _conflict(sc, tstate, cand_world, ego_len, ego_wid, ped_size, acfg, rng):
    """Draw the pedestrian's crossing: (p0 (2,), walk_yaw, walk (2,), speed, plan track, params)."""
    dt = 0.1
    n_plan = len(sc.plan_frames)
    i = int(rng.integers(len(cand_world)))
    k = int(rng.integers(acfg.conflict_steps[0], acfg.conflict_steps[1] + 1))
    pose = cand_world[i, k - 1]
    head = np.array([np.cos(pose[2]), np.sin(pose[2])])
    conflict = pose[:2] + head * (0.5 * ego_len + rng.uniform(0.0, 0.4))
    sigma = float(rng.choice([-1.0, 1.0]))
    # Crossing angle: 90 degrees to the candidate's heading, up to approach_deg towards the ego.
    beta = np.deg2rad(rng.uniform(-15.0, acfg.approach_deg))
    walk_yaw = float(pose[2] - sigma * (np.pi / 2 + beta))
    walk = np.array([np.cos(walk_yaw), np.sin(walk_yaw)])
    v_ped = float(rng.uniform(*acfg.pedestrian_speed_mps))
    p0 = conflict - walk * v_ped * k * dt  # pedestrian centre at frame0
    plan = p0 + walk * v_ped * dt * np.arange(1, n_plan + 1)[:, None]  # Shape: (plan, 2)
    params = {"candidate": i, "conflict_step": k, "side": sigma, "pedestrian_speed_mps": v_ped,
              "walk_yaw": walk_yaw}
    return p0, walk_yaw, walk, v_ped, plan, params


def _placements(net, drivable, sensor0, p0, walk_yaw, ego_pose, ego_size, ped_size, acfg, rng):
    """Occluder poses at frame0 that block every sight line from the sensor to the pedestrian.

    Returns (xy (M, 2), yaw (M,), lane (M,) sample index or -1 for straight, lateral (M,)).
    """
    occ_len, occ_wid = acfg.occluder_size_m
    m = acfg.margin_m
    corners = box_corners(p0, walk_yaw, ped_size, ped_size)  # Shape: (4, 2)
    near = np.flatnonzero(np.linalg.norm(net.sample_xy - sensor0, axis=1) < acfg.search_radius_m)
    offsets = np.asarray(acfg.lateral_offsets_m)
    lane_yaw = net.sample_yaw[near]
    normal = np.stack([-np.sin(lane_yaw), np.cos(lane_yaw)], axis=1)  # Shape: (M, 2)
    xy = [(net.sample_xy[near][:, None] + normal[:, None] * offsets[None, :, None]).reshape(-1, 2)]
    yaw = [np.repeat(lane_yaw, len(offsets))]
    lane = [np.repeat(near, len(offsets))]
    lateral = [np.tile(offsets, len(near))]
    if acfg.allow_straight:
        mid = 0.5 * (sensor0 + p0)
        n = 256
        rad = np.sqrt(rng.uniform(0, 1, n)) * (0.5 * np.linalg.norm(p0 - sensor0) + 0.5 * occ_len)
        ang = rng.uniform(-np.pi, np.pi, n)
        xy.append(mid + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1))
        yaw.append(rng.uniform(-np.pi, np.pi, n))
        lane.append(np.full(n, -1))
        lateral.append(np.zeros(n))
    xy, yaw, lane, lateral = (np.concatenate(v) for v in (xy, yaw, lane, lateral))
    blocks = _segments_hit_boxes(
        np.repeat(sensor0[None], 4, axis=0), corners, xy, yaw, 0.5 * occ_len, 0.5 * occ_wid
    ).all(axis=1)
    ok = blocks & ~obb_overlap(xy, yaw, occ_len + 2 * m, occ_wid + 2 * m, p0, walk_yaw,
                               ped_size, ped_size)
    ok &= ~obb_overlap(xy, yaw, occ_len + 2 * m, occ_wid + 2 * m, ego_pose[:2], ego_pose[2],
                       *ego_size)
    idx = np.flatnonzero(ok)
    if idx.size and drivable is not None:
        idx = idx[shapely.contains(drivable, shapely.points(xy[idx]))]
    return xy[idx], yaw[idx], lane[idx], lateral[idx]


def _occluder_track(net, drivable_buf, xy, yaw, lane, lateral, u, steps, rng):
    """(F, 5) occluder states along its lane (or straight), or None off the map/graph."""
    dt = 0.1
    if lane >= 0:
        path = lane_path(net, int(net.sample_lane[lane]), float(net.sample_s[lane]),
                         -u * dt * steps[0] + 1.0, u * dt * steps[-1] + 1.0, rng)
        if path is None:
            return None
        line, s0 = path
        occ_xy, occ_yaw = along(line, s0 + u * dt * steps)
        occ_xy = occ_xy + lateral * np.stack([-np.sin(occ_yaw), np.cos(occ_yaw)], axis=1)
    else:
        d = np.array([np.cos(yaw), np.sin(yaw)])
        occ_xy = xy + d * (u * dt * steps)[:, None]
        occ_yaw = np.full(len(steps), yaw)
        if drivable_buf is not None and not np.all(
            shapely.contains(drivable_buf, shapely.points(occ_xy))
        ):
            return None
    vel = np.stack([np.cos(occ_yaw), np.sin(occ_yaw)], axis=1) * u
    return np.concatenate([occ_xy, occ_yaw[:, None], vel], axis=1)


def _shadow_walk(tstate, occ, p0, n_obs, ped_size, acfg, far_m):
    """(obs, 2) pedestrian centres inside the occluder's shadow, built backwards from p0."""
    occ_len, occ_wid = acfg.occluder_size_m
    r = 0.5 * np.sqrt(2.0) * ped_size + 0.1
    step_max = acfg.pedestrian_max_speed_mps * 0.1
    out = np.empty((n_obs, 2))
    p = p0.copy()
    for t in range(n_obs - 1, -1, -1):
        box = box_corners(occ[t, :2], occ[t, 2], occ_len, occ_wid)
        safe = _shadow_safe(tstate[t, :2], box, far_m, r)
        if safe.is_empty:
            return None
        if not safe.contains(Point(p)):
            q = np.asarray(shapely.ops.nearest_points(safe, Point(p))[0].coords[0])
            if t == n_obs - 1 or np.linalg.norm(q - p) > step_max:
                return None
            p = q
        out[t] = p
    return out


def _attempt(rec, net, drivable, sc, tstate, cand_world, ped_size, acfg, sim_cfg, rng):
    """One draw; returns (occluder (F,5), pedestrian (F,5), parameters) or a failure reason."""
    n_obs = len(sc.obs_frames)
    ego_size = (float(rec.length[sc.ego]), float(rec.width[sc.ego]))
    occ_len, occ_wid = acfg.occluder_size_m
    m = acfg.margin_m
    p0, walk_yaw, walk, v_ped, ped_plan, params = _conflict(
        sc, tstate, cand_world, *ego_size, ped_size, acfg, rng)
    ego0 = tstate[n_obs - 1]
    if obb_overlap(p0, walk_yaw, ped_size + 2 * m, ped_size + 2 * m, ego0[:2], ego0[2], *ego_size):
        return "pedestrian would start on the target"
    xy, yaw, lane, lateral = _placements(net, drivable, ego0[:2], p0, walk_yaw, ego0, ego_size,
                                         ped_size, acfg, rng)
    if len(xy) == 0:
        return "no room for an occluder that blocks the view"
    steps = np.arange(-(n_obs - 1), len(sc.plan_frames) + 1)
    buf = drivable.buffer(1.0) if drivable is not None else None
    reason = "occluder path leaves the map or hits the target"
    on_lane, straight = np.flatnonzero(lane >= 0), np.flatnonzero(lane < 0)
    for pick in range(acfg.picks_per_attempt):
        # Lane-following placements first; straight crossings only when there are none left.
        pool = on_lane if on_lane.size and (pick < acfg.picks_per_attempt - 2 or not straight.size) else straight
        if pool.size == 0:
            pool = on_lane
        j = int(rng.choice(pool))
        u = float(rng.uniform(*acfg.occluder_speed_mps))
        occ = _occluder_track(net, buf, xy[j], yaw[j], lane[j], lateral[j], u, steps, rng)
        if occ is None or obb_overlap(occ[:, :2], occ[:, 2], occ_len + 2 * m, occ_wid + 2 * m,
                                      tstate[:, :2], tstate[:, 2], *ego_size).any():
            continue
        ped_obs = _shadow_walk(tstate, occ, p0, n_obs, ped_size, acfg, sim_cfg.lidar.range_m + 20)
        if ped_obs is None:
            reason = "pedestrian cannot stay in the shadow"
            continue
        ped_xy = np.concatenate([ped_obs, ped_plan])
        ped_vel = np.gradient(ped_xy, 0.1, axis=0)
        ped_vel[n_obs:] = walk * v_ped
        speed = np.linalg.norm(ped_vel, axis=1)
        ped_yaw = np.where(speed > 0.05, np.arctan2(ped_vel[:, 1], ped_vel[:, 0]), walk_yaw)
        ped = np.concatenate([ped_xy, ped_yaw[:, None], ped_vel], axis=1)
        params.update(occluder_speed_mps=u, occluder_path="lane" if lane[j] >= 0 else "straight",
                      lateral_offset_m=float(lateral[j]))
        return occ, ped, params
    return reason


def generate_augmentation(
    recording: Recording,
    roadmap: RoadMap,
    target_id: str,
    frame0: int,
    seed: int = 0,
    sim_cfg: SimConfig = _SIM,
    cand_cfg: CandidateConfig = _CAND,
    max_attempts: int | None = None,
    acfg: AdversaryConfig = _ADV,
    wcfg: WindowConfig = _WIN,
    scenario=None,
    blocks: str = "ego",
) -> Augmentation:
    """An adversarial occluder + pedestrian for ``target_id``'s window ending at ``frame0``: the
    ``parallel`` family of the constructive generator (``cobev.scenarios.constructive``), with no
    eligibility rule (the dashboard's "Generate adversarial" button). Twins of windows (mining,
    evaluate, the dashboard's twin rows, ``cobev augment``) come from
    ``cobev.scenarios.twins.make_twin`` instead.

    ``scenario`` gives the window's supporters (default: ``make_scenario`` with seed 0);
    ``max_attempts`` and ``acfg`` belong to the old sampler (:func:`sample_augmentation`) and are
    ignored here.

    Raises:
        AugmentationError: a bad request, or no placement (the message says why).
    """
    from cobev.scenarios.constructive import construct_augmentation
    from cobev.scenarios.windows import make_scenario

    del max_attempts, acfg
    if scenario is None:
        base = target_scenario(recording, target_id, frame0, wcfg)
        try:
            scenario = make_scenario(recording, frame0, base.ego, wcfg, 0)
        except ValueError as err:
            raise AugmentationError(str(err)) from None
    return construct_augmentation(recording, roadmap, scenario, blocks, seed, sim_cfg, cand_cfg,
                                  wcfg)


def sample_augmentation(
    recording: Recording,
    roadmap: RoadMap,
    target_id: str,
    frame0: int,
    seed: int = 0,
    sim_cfg: SimConfig = _SIM,
    cand_cfg: CandidateConfig = _CAND,
    max_attempts: int | None = None,
    acfg: AdversaryConfig = _ADV,
    wcfg: WindowConfig = _WIN,
) -> Augmentation:
    """The previous generator, kept as the benchmark's peer: rejection sampling with
    re-simulation. Returns the first seeded draw whose required checks pass (``aug.ok``);
    ``attempts`` counts the draws tried.

    Raises:
        AugmentationError: unknown track id, a window outside the recording, a target absent from
            part of the window or not a vehicle, or no draw succeeding in ``max_attempts``
            (the message names the target and the most common reason, e.g. no room for an
            occluder).
    """
    from cobev.scenarios.identify import ego_candidates_world

    sc = target_scenario(recording, target_id, frame0, wcfg)
    net = lane_net(roadmap)
    drivable = roadmap.drivable_area if len(roadmap.lanelets) else None
    _, tstate = recording.track(sc.ego)
    frames_t, _ = recording.track(sc.ego)
    tstate = tstate[np.searchsorted(frames_t, sc.frames)]  # Shape: (obs + plan, 5)
    cand_world = ego_candidates_world(recording, sc, cand_cfg)
    occ_id, ped_id = free_ids(recording)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(frame0)]))
    tries = acfg.max_attempts if max_attempts is None else int(max_attempts)
    reasons: dict[str, int] = {}
    for attempt in range(1, tries + 1):
        out = _attempt(recording, net, drivable, sc, tstate, cand_world, sim_cfg.pedestrian_size_m, acfg,
                       sim_cfg, rng)
        if isinstance(out, str):
            reasons[out] = reasons.get(out, 0) + 1
            continue
        occ, ped, params = out
        aug = Augmentation(
            target_id=str(target_id), frame0=int(frame0), occluder_id=occ_id, pedestrian_id=ped_id,
            occluder_frames=sc.frames, occluder_state=occ, occluder_size=acfg.occluder_size_m,
            pedestrian_frames=sc.frames, pedestrian_state=ped,
            pedestrian_size_m=sim_cfg.pedestrian_size_m, kind="adversarial",
            parameters=params, seed=int(seed), attempts=attempt,
        )
        aug = aug.with_checks(check_augmentation(recording, aug, roadmap, sim_cfg, cand_cfg, wcfg,
                                                 margin_m=0.0))
        if aug.ok:
            return aug
        failed = [k for k in REQUIRED_CHECKS if not aug.checks.get(k, False)]
        reason = "check failed: " + ",".join(failed)
        reasons[reason] = reasons.get(reason, 0) + 1
    top = max(reasons, key=reasons.get) if reasons else "no attempts"
    raise AugmentationError(
        f"no augmentation for target {target_id} at frame0 {frame0} of "
        f"{recording.scene}/{recording.name} after {tries} attempts; most common reason: "
        f"{top}; all: {reasons}"
    )
