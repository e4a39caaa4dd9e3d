"""Augmented twins of windows (paper section "Augment", DESIGN.md section 4): the one entry point,
:func:`make_twin`, that ``cobev identify --augment`` (mining), ``cobev evaluate`` (collect),
``cobev augment`` and the dashboard call; the one seed rule, :func:`twin_seed`.

A twin adds an occluder and a pedestrian to a window: the pedestrian meets the ego's *recorded*
path in the planning window (at planning step k it overlaps the recorded box by ``overlap_m``
just ahead of its bumper, then stops on the path's centre line), unseen by the ego at every
observed frame and seen by some supporter; some candidate avoids it (braking). The occluder is
a named family, reported on its own:

- ``crossing`` (the default; the paper's occluder "crosses in front of" the blinded agent): a
  vehicle (truck, van or car) whose own path crosses the ego's view ahead during the
  observation window and that has moved off the ego's path by the planning window, the
  pedestrian walking in its shadow. Built by geometry (:func:`construct_crossing`):

  1. occluder poses at t = 0: the map's lane-centreline points ahead of the ego (between its
     front and the farthest conflict point), 0.5 .. ``lane_search_m`` beside its path, whose
     lane heads across the ego's heading (at least ``min_angle_deg``) and away from the path
     (a through-driver, a left- or right-turner, a car out of a side lane that has just crossed
     in front of the ego); the occluder drives along the lane graph (``lanes.lane_path``) with
     one of ``occluder_profiles`` (a constant speed, or pulling away from rest to a speed at
     t = 0) or with a speed profile timed to a gap in the recorded traffic
     (:func:`_gap_timed`, ``gap_timing``, tried first): on a grid of (arc position along its
     path, frame) cells, the cells where its box would touch a recorded agent, leave the
     drivable area or (planning frames) touch the ego's recorded path still ahead are
     occupied, and per pose the first ``gap_per_pose`` candidates whose space-time track
     avoids every occupied cell and meets the ego's forward sight line at an observed frame
     are kept: "stands until t_go, then pulls away at a to speed u" or "arrives, brakes to
     stand at its t = 0 pose from t_stop, goes at t_go" (a <= 3 m/s^2, u <= 12 m/s, never
     reversing; ``parameters["occluder_profile"]``, ``occluder_t_go_s``, ``occluder_t_stop_s``,
     ``occluder_accel_mps2``, ``occluder_speed_mps`` describe it). Only where no lane
     placement passes every test: straight crossings of the
     recorded path just ahead of its front bumper (at ``straight_angles_deg`` to it), the
     occluder ``straight_gaps_m`` beside the path at t = 0, kept on the drivable area
     (``parameters["occluder_path"]`` says ``lane`` or ``straight``);
  2. pedestrians, on the side the occluder moves to: for each conflict step k, walking speed and
     walking angle (square across the path, or from further ahead), the pedestrian's straight
     walk to the recorded path; before it starts (``approach_s`` before t = 0, longer first) it
     waits in place or walks with the occluder, in its shadow (``gait``);
  3. tests, analytic and vectorised, cheapest first: at t = 0 every sight line from the ego
     (and, for ``blocks="supporter"``, one supporter) to the pedestrian's corners crosses the
     occluder; the occluder's own track: at every planning frame it clears the part of the
     ego's recorded path still ahead by ``path_margin_m`` (it has moved on), it meets the ego's
     forward sight line (:func:`forward_sight_lines`) at some observed frame (it crosses the
     view ahead), it stays on the drivable area (1 m shoulder) and clear of every agent at
     every frame; then the pedestrian hidden at every observed frame and clear of every agent
     and of the occluder;
  4. the passing placements, in the seeded order (those a helping supporter in lidar range can
     see past first), get one re-simulation each (``constructive.resimulate_first``), at most
     ``max_checks``: the checks of ``check_augmentation`` and "a supporter sees the pedestrian
     at some observed frame";
  5. where every placement of 1-4 fails, a rescue search (:func:`_rescue`,
     ``CrossingConfig.rescue``, its own seeded stream): up to ``rescue_per_pose`` gap-timed
     profiles per pose and ``rescue_chunks`` chunks give a pool of placements passing 3; the
     ones not re-simulated yet whose occluder stays on the drivable area at every frame and
     whose pedestrian meets one of the ego's candidates get re-simulated (``max_checks`` more),
     those a supporter sees past every box (occluder, ego, recorded agents) first
     (``parameters["rescue"]`` is True on its twins). A window 1-4 serves gets the same twin
     with or without it; the error of a window neither serves is that of 1-4.

- ``parallel``: a truck (or van) beside the path with the pedestrian stepping out past its front
  (the Euro NCAP obstructed-pedestrian layout; ``constructive.construct_augmentation``). Beside
  a parallel truck every straight candidate has the same clearance, so the blind ego's rate on
  this family depends on the tie rule; report it beside the crossing family, never for both.

Eligible windows (Table 1's twins): the ego is present throughout, drives at least
``min_ego_speed_mps`` (2 m/s) at t = 0 and has at least one supporter; otherwise
:class:`AugmentationError` names the reason (``ego_too_slow``, ``no_supporter``).
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from dataclasses import dataclass

import numpy as np
import shapely

from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.geometry import box_corners
from cobev.scenarios.augment import Augmentation, AugmentationError
from cobev.scenarios.candidates import CandidateConfig
from cobev.scenarios.checks import drivable_with_shoulder
from cobev.scenarios.collisions import obb_overlap
from cobev.scenarios.constructive import (
    ConstructiveConfig,
    construct_augmentation,
    resimulate_first,
    segments_hit_box,
    window_recording,
)
from cobev.scenarios.windows import Scenario, WindowConfig, scenario_rng

#: The occluder families, the default first.
FAMILIES = ("crossing", "parallel")
#: Eligible twins: the ego drives at least this fast at t = 0 (both families).
MIN_EGO_SPEED_MPS = 2.0
#: The ego's forward sight line reaches this far beyond its recorded path's end.
VIEW_AHEAD_M = 10.0
DT_S = 0.1
#: Columns of a speed profile row (:func:`_profile`).
PROFILE_COLUMNS = ("arrival_speed_mps", "arrival_decel_mps2", "t_stop_s", "t_go_s",
                   "accel_mps2", "speed_mps")
#: A time far before the window: a profile with ``t_go`` = -_NEVER drives at a constant speed.
_NEVER = 1e3


@dataclass(frozen=True)
class CrossingConfig:
    """The discrete placements of the crossing family (module docstring).

    Attributes:
        occluder_sizes_m: (length, width) tried, with ``occluder_types`` (truck, van, car).
        conflict_steps: planning steps (1-based) at which the pedestrian meets the recorded box.
        occluder_profiles: (speed at t = 0, acceleration) of the occluder along its path:
            acceleration 0 is a constant speed; > 0: it waited (beside the ego's path, for a
            gap) and pulled away from rest to reach the speed at t = 0.
        min_angle_deg: the occluder's heading crosses the ego's by at least this much.
        lane_search_m: lane points up to this far beside the ego's path are tried.
        straight_angles_deg: angles to the path of the straight fallback crossings.
        straight_gaps_m: straight fallback: gap between the path's edge and the occluder at t = 0.
        pedestrian_speeds_mps: walking speeds tried (all within the checks' bounds).
        walk_angles_deg: 0: square across the path; > 0: turned to come from further ahead.
        approach_s: seconds before t = 0 the walk starts (longer first; 0: a dart-out at t = 0).
        gaits: before its walk the pedestrian ``wait``s or ``follow``s the occluder.
        overlap_m: how far the pedestrian reaches into the recorded box at step k, across.
        margin_m: clearance between added boxes and every agent at every frame.
        path_margin_m: the occluder's clearance to the ego's recorded path still ahead, at
            every planning frame.
        gap_timing: also try, per pose, speed profiles timed to the gaps in the recorded
            traffic (:func:`_gap_timed`); gap_first: those before the fixed profiles.
        gap_step_s: the candidates' t_go / t_stop every this many seconds of the observation.
        gap_accels_mps2, gap_speeds_mps: stand-and-go: pull away at these accelerations to
            these speeds; an arrival leaves at the largest of each.
        gap_arrival_speeds_mps: arrive-stop-go: arriving at these speeds, braking at
            ``gap_accels_mps2``; gap_depart_s: then going at these times >= 0.
        gap_cell_m: the grid's arc spacing; gap_per_pose: candidates kept per pose.
        chunk: placements built and tested together; max_chunks: at most this many chunks.
        max_checks: re-simulations tried before giving up.
        rescue: where every placement above fails, search again (:func:`_rescue`): up to
            ``rescue_per_pose`` gap-timed profiles per pose and ``rescue_chunks`` chunks, a
            pool of at most ``rescue_pool`` placements that pass the geometry, of which the
            ones that pass the cheap forms of the re-simulated checks are re-simulated
            (``max_checks`` more at most). Windows the first search serves are unchanged.
    """

    occluder_sizes_m: tuple[tuple[float, float], ...] = ((10.0, 2.5), (6.0, 2.2), (4.6, 1.9))
    occluder_types: tuple[str, ...] = ("truck", "van", "car")
    conflict_steps: tuple[int, ...] = (5, 6, 7, 8, 9, 10, 4, 3)
    occluder_profiles: tuple[tuple[float, float], ...] = (
        (1.0, 0.0), (2.0, 0.0), (3.0, 0.0), (6.5, 2.5))
    min_angle_deg: float = 30.0
    lane_search_m: float = 12.0
    straight_angles_deg: tuple[float, ...] = (90.0, 60.0, 120.0)
    straight_gaps_m: tuple[float, ...] = (0.5, 1.5, 3.0)
    pedestrian_speeds_mps: tuple[float, ...] = (1.2, 1.8, 2.4, 3.0)
    walk_angles_deg: tuple[float, ...] = (0.0, 35.0, 60.0)
    approach_s: tuple[float, ...] = (1.5, 0.0)
    gaits: tuple[str, ...] = ("wait", "follow")
    overlap_m: float = 0.3
    margin_m: float = 0.2
    path_margin_m: float = 0.3
    gap_timing: bool = True
    gap_first: bool = True
    gap_step_s: float = 0.1
    gap_accels_mps2: tuple[float, ...] = (1.0, 2.0, 3.0)
    gap_speeds_mps: tuple[float, ...] = (3.0, 6.0, 9.0, 12.0)
    gap_arrival_speeds_mps: tuple[float, ...] = (2.0, 4.0, 6.0)
    gap_depart_s: tuple[float, ...] = (0.0, 0.3, 0.6)
    gap_cell_m: float = 0.5
    gap_per_pose: int = 3
    chunk: int = 96
    max_chunks: int = 4
    max_checks: int = 6
    rescue: bool = True
    rescue_per_pose: int = 9
    rescue_chunks: int = 16
    rescue_pool: int = 96


_SIM = SimConfig()
_CAND = CandidateConfig()
_WIN = WindowConfig()
_XCFG = CrossingConfig()
_PCFG = ConstructiveConfig()


def twin_seed(seed: int, scene: str, recording: str, frame0: int, ego_id: str) -> int:
    """The one seed rule of twins: the twin of window (scene, recording, frame0, ego_id) under
    base ``seed`` is drawn with this seed (``scenario_rng`` stream ``"twin"``), whoever asks
    for it (:func:`make_twin` applies it)."""
    key = (str(scene), str(recording), int(frame0), str(ego_id))
    return int(scenario_rng(seed, key, "twin").integers(2**31))


def make_twin(
    recording: Recording,
    roadmap: RoadMap | None,
    scenario: Scenario,
    family: str = "crossing",
    seed: int = 0,
    sim: SimConfig | None = None,
    blocks: str = "ego",
    cand: CandidateConfig = _CAND,
    wcfg: WindowConfig = _WIN,
) -> Augmentation:
    """The augmented twin of ``scenario``'s window (module docstring).

    Args:
        recording, roadmap: the data (the map gives the lanes and the drivable area).
        scenario: the window, its ego and its supporters (``scenario.comm``).
        family: ``"crossing"`` (default) or ``"parallel"``.
        seed: the *base* seed (``cobev identify/evaluate --seed``); the twin's own seed is
            ``twin_seed(seed, *scenario.key)``, so every caller gets the same twin.
        sim: sensor model (default ``SimConfig()``).
        blocks: ``"ego"`` or ``"supporter"`` (the occluder also blinds one supporter).

    Raises:
        AugmentationError: the window is not eligible or no placement passes (the message and
            ``constraint`` say why).
    """
    sim = sim or _SIM
    if family not in FAMILIES:
        raise AugmentationError(f"unknown occluder family {family!r}; choose one of "
                                f"{', '.join(FAMILIES)}", "family")
    sc = scenario
    where = f"target {sc.ego_id} at frame0 {sc.frame0} of {recording.scene}/{recording.name}"
    state = recording.state_at(sc.ego, int(sc.frame0))
    speed0 = float(np.hypot(state[3], state[4]))
    min_speed = MIN_EGO_SPEED_MPS
    if speed0 < min_speed:
        raise AugmentationError(
            f"no augmentation for {where}: the ego drives {speed0:.1f} m/s, below "
            f"{min_speed:.1f} m/s, so there is no path ahead to put a pedestrian on",
            "ego_too_slow", speed_mps=speed0, min_speed_mps=float(min_speed))
    if not len(sc.comm):
        raise AugmentationError(
            f"no augmentation for {where}: the window has no supporter, so no one could see "
            "the hidden pedestrian (twins need at least one)", "no_supporter", supporters=0)
    tseed = twin_seed(seed, *sc.key)
    if family == "parallel":
        return construct_augmentation(recording, roadmap, sc, blocks, tseed, sim, cand, wcfg)
    return construct_crossing(recording, roadmap, sc, blocks, tseed, sim, cand, wcfg)


# ---------------------------------------------------------------------------- crossing family


def _hidden(sensors, occ, ped, frames, ped_size, hl, hw) -> np.ndarray:
    """(P,) bool: every sight line from every sensor (S, n_obs, 2) to the pedestrian's corners
    crosses the occluder (half sizes ``hl``, ``hw`` (P,)) at each of ``frames`` (every fifth
    frame first, then the rest on the placements still standing)."""
    frames = np.asarray(frames)
    if len(frames) > 8:
        first = _hidden(sensors, occ, ped, frames[::-5], ped_size, hl, hw)
        out = np.zeros(len(occ), bool)
        live = np.flatnonzero(first)
        if len(live):
            rest = np.delete(frames, np.arange(len(frames) - 1, -1, -5))  # sorted frames
            out[live] = _hidden_at(sensors, occ[live], ped[live], rest, ped_size, hl[live],
                                   hw[live])
        return out
    return _hidden_at(sensors, occ, ped, frames, ped_size, hl, hw)


def _hidden_at(sensors, occ, ped, frames, ped_size, hl, hw) -> np.ndarray:
    """:func:`_hidden` at ``frames``, all of them in one test."""
    o, p = occ[:, frames], ped[:, frames]
    c = box_corners(p[..., :2], p[..., 2], ped_size, ped_size)  # Shape: (P, F, 4, 2)
    ok = np.ones(len(occ), bool)
    for s in sensors:
        hit = segments_hit_box(s[frames][None, :, None, :], c, o[:, :, None, :2],
                               o[:, :, None, 2], hl[:, None, None], hw[:, None, None])
        ok &= hit.all(axis=(1, 2))
    return ok


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _occluder_poses(net, ego_states, n_obs, ego_size, x_max, xcfg, straight):
    """Occluder poses at t = 0: (xy (Q, 2), yaw (Q,), side (Q,) +1 left / -1 right of the ego,
    lane sample (Q,) or -1 for straight, size index (Q,))."""
    L, W = ego_size
    p0 = ego_states[n_obs - 1]
    e0 = np.array([np.cos(p0[2]), np.sin(p0[2])])
    n0 = np.array([-e0[1], e0[0]])
    sizes = np.asarray(xcfg.occluder_sizes_m)
    min_sin = np.sin(np.deg2rad(xcfg.min_angle_deg))
    if not straight:
        if net is None:
            return None
        rel = net.sample_xy - p0[:2]
        x, y = rel @ e0, rel @ n0
        phi = _wrap(net.sample_yaw - p0[2])
        keep = ((x > 0.5 * L) & (x < x_max) & (np.abs(y) > 0.5 * W + 0.5)
                & (np.abs(y) < xcfg.lane_search_m) & (np.abs(np.sin(phi)) >= min_sin)
                & (np.sign(np.sin(phi)) == np.sign(y)))  # heading across and away from the path
        idx = np.flatnonzero(keep)
        q, si = np.repeat(idx, len(sizes)), np.tile(np.arange(len(sizes)), len(idx))
        return (net.sample_xy[q], net.sample_yaw[q], np.sign(y[q]), q, si)
    # Straight crossings of the recorded path just ahead of its front bumper at the
    # planning-window frames.
    js = np.arange(n_obs - 1, ego_states.shape[0], 3)
    combos = np.array(list(itertools.product(js, np.deg2rad(xcfg.straight_angles_deg),
                                             (1.0, -1.0), xcfg.straight_gaps_m,
                                             range(len(sizes)))), dtype=np.float64)
    j, th, side, gap, si = combos.T
    j, si = j.astype(np.int64), si.astype(np.int64)
    ej = np.stack([np.cos(ego_states[j, 2]), np.sin(ego_states[j, 2])], axis=1)
    nj = np.stack([-ej[:, 1], ej[:, 0]], axis=1)
    d = np.cos(th)[:, None] * ej + (side * np.sin(th))[:, None] * nj
    ln, wd = sizes[si, 0], sizes[si, 1]
    d0 = (0.5 * W + gap + 0.5 * wd * np.abs(np.cos(th))) / np.sin(th) + 0.5 * ln
    cross = ego_states[j, :2] + ej * (0.5 * L + 0.5 * wd / np.sin(th))[:, None]
    xy = cross + d * d0[:, None]
    rel = cross - p0[:2]
    ahead = (rel @ e0 > 0.5 * L) & (rel @ e0 < x_max)
    return (xy[ahead], np.arctan2(d[ahead, 1], d[ahead, 0]), side[ahead],
            np.full(int(ahead.sum()), -1), si[ahead])


def _pedestrians(ego_states, n_obs, n_plan, ego_size, ped_size, xcfg):
    """Pedestrian walks per side: dict side -> arrays over options (k, v, beta)."""
    L, W = ego_size
    out = {}
    combos = np.array(list(itertools.product(
        [k for k in xcfg.conflict_steps if 1 <= k <= n_plan], xcfg.pedestrian_speeds_mps,
        np.deg2rad(xcfg.walk_angles_deg))), dtype=np.float64)
    k, v, beta = combos.T
    ki = k.astype(np.int64)
    pose_k = ego_states[n_obs - 1 + ki]
    e = np.stack([np.cos(pose_k[:, 2]), np.sin(pose_k[:, 2])], axis=1)
    lat_k = 0.5 * W + 0.5 * ped_size - xcfg.overlap_m
    for side in (1.0, -1.0):
        n = side * np.stack([-e[:, 1], e[:, 0]], axis=1)
        w = -(n * np.cos(beta)[:, None] + e * np.sin(beta)[:, None])  # walking direction
        p_k = pose_k[:, :2] + e * (0.5 * L) + n * lat_k
        p_0 = p_k - w * (v * ki * DT_S)[:, None]
        out[side] = dict(k=ki, v=v, beta=beta, w=w, p_k=p_k, p_0=p_0,
                         stop=v * ki * DT_S + lat_k / np.cos(beta))
    return out


def _ramp(tau, a, u):
    """Distance and speed after ``tau`` >= 0 s of pulling away from rest at ``a`` (> 0) up to
    speed ``u`` (then cruising at ``u``); 0 where ``u`` is 0."""
    a_safe = np.where(a > 0, a, 1.0)
    tc = u / a_safe  # when it reaches u
    dist = np.where(tau <= tc, 0.5 * a_safe * tau ** 2, u * (tau - 0.5 * tc))
    return dist, np.minimum(a_safe * tau, u)


def _profile(prof, t):
    """(P, F) arc displacement from the t = 0 pose and (P, F) speed of the speed profiles
    ``prof`` (P, 6), columns :data:`PROFILE_COLUMNS`: the occluder arrives at
    ``arrival_speed`` and brakes at ``arrival_decel`` to stand from ``t_stop`` (no arrival
    where that speed is 0), stands until ``t_go``, then pulls away at ``accel`` up to
    ``speed`` (``t_stop <= t_go``; a constant speed: ``t_go`` = -:data:`_NEVER`). It never
    reverses; the displacement is 0 at t = 0."""
    u_in, a_in, t_stop, t_go, a, u = (prof[:, i, None] for i in range(6))
    tt = t[None]
    out, v_out = _ramp(np.maximum(tt - t_go, 0.0), a, u)
    out0, _ = _ramp(np.maximum(-t_go, 0.0), a, u)
    inn, v_in = _ramp(np.maximum(t_stop - tt, 0.0), a_in, u_in)
    inn0, _ = _ramp(np.maximum(t_stop, 0.0), a_in, u_in)
    return (out - out0) - (inn - inn0), v_out + v_in


def _fixed_profiles(xcfg) -> np.ndarray:
    """(N, 6) ``occluder_profiles`` as :func:`_profile` rows: (speed at t = 0, 0) a constant
    speed; (speed, acceleration > 0): pulled away from rest to reach the speed at t = 0."""
    rows = []
    for u0, acc in xcfg.occluder_profiles:
        t_go = -u0 / acc if acc > 0 else -_NEVER
        rows.append((0.0, 0.0, -_NEVER, t_go, acc if acc > 0 else 1.0, u0))
    return np.asarray(rows, dtype=np.float64).reshape(-1, 6)


@functools.lru_cache(maxsize=8)
def _gap_profile_rows(xcfg, n_obs: int) -> np.ndarray:
    """(N, 6) the gap-timed candidates (:func:`_profile` rows), in the order tried: the
    occluder stands (its t = 0 pose minus the distance it drives by t = 0) until ``t_go``, an
    observed frame, then pulls away; or it arrives, stops at its t = 0 pose at ``t_stop``, an
    observed frame, and pulls away at ``t_go`` >= 0."""
    step = max(1, round(xcfg.gap_step_s / DT_S))
    times = -DT_S * np.arange(1, n_obs, step)[::-1]  # observed frames before t = 0, from -0.1 s
    rows = []
    for t_go, a, u in itertools.product(times, xcfg.gap_accels_mps2, xcfg.gap_speeds_mps):
        rows.append((0.0, 0.0, -_NEVER, t_go, a, u))
    for u_in, a_in, t_stop, t_go in itertools.product(
            xcfg.gap_arrival_speeds_mps, xcfg.gap_accels_mps2, times, xcfg.gap_depart_s):
        rows.append((u_in, a_in, t_stop, t_go, max(xcfg.gap_accels_mps2),
                     max(xcfg.gap_speeds_mps)))
    out = np.asarray(rows, dtype=np.float64).reshape(-1, 6)
    out.flags.writeable = False
    return out


def _lane_paths(net, lane, back, ahead, rng, fallback=None) -> dict:
    """Lane sample -> (polyline, arc of the sample along it) for each sample in ``lane`` (>= 0),
    reaching ``back`` m before and ``ahead`` after it (``fallback`` (back, ahead) where the lane
    graph ends first); samples with neither are left out."""
    from cobev.scenarios.lanes import lane_path

    paths = {}
    for q in np.unique(lane[lane >= 0]):
        path = lane_path(net, int(net.sample_lane[q]), float(net.sample_s[q]), back, ahead, rng)
        if path is None and fallback is not None and tuple(fallback) != (back, ahead):
            path = lane_path(net, int(net.sample_lane[q]), float(net.sample_s[q]), *fallback,
                             rng)
        if path is not None:
            paths[int(q)] = path
    return paths


def _place(paths, pose_xy, pose_yaw, lane, ds):
    """(P, K, 2) centres and (P, K) headings of occluders displaced ``ds`` (P, K) along their
    lane path (``paths``, :func:`_lane_paths`) or straight from the t = 0 poses; NaN beyond the
    path's ends."""
    from cobev.scenarios.lanes import along

    P, K = ds.shape
    xy, yaw = np.full((P, K, 2), np.nan), np.full((P, K), np.nan)
    straight = lane < 0
    if straight.any():
        d = np.stack([np.cos(pose_yaw[straight]), np.sin(pose_yaw[straight])], axis=1)
        xy[straight] = pose_xy[straight, None] + d[:, None] * ds[straight, :, None]
        yaw[straight] = pose_yaw[straight, None]
    for q, (line, s0) in paths.items():
        rows = np.flatnonzero(lane == q)
        if not len(rows):
            continue
        s = s0 + ds[rows]
        length = float(np.linalg.norm(np.diff(line, axis=0), axis=1).sum())
        p, h = along(line, s.ravel())
        inside = ((s >= -1e-9) & (s <= length + 1e-9))[..., None]
        xy[rows] = np.where(inside, p.reshape(len(rows), K, 2), np.nan)
        yaw[rows] = np.where(inside[..., 0], h.reshape(len(rows), K), np.nan)
    return xy, yaw


def _occluder_tracks(paths, pose_xy, pose_yaw, lane, prof, t):
    """(P, F, 5) occluder tracks along a lane path (:func:`_lane_paths`) or straight, with the
    speed profiles ``prof`` of :func:`_profile` (NaN rows where the lane path ends)."""
    ds, v = _profile(prof, t)
    xy, yaw = _place(paths, pose_xy, pose_yaw, lane, ds)
    vel = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1) * v[..., None]
    return np.concatenate([xy, yaw[..., None], vel], axis=-1)


def _pedestrian_tracks(pk, occ, t, n_obs, approach, follow):
    """(P, F, 5) pedestrian tracks: waits (or follows the occluder) until -approach, then walks
    along ``w`` at ``v`` and stops on the path's centre line."""
    w, v = pk["w"], pk["v"]
    stop = pk["stop"] + v * approach  # from where the walk starts
    start = -approach  # Shape: (P,)
    s_pos = pk["p_0"] - w * (v * approach)[:, None]  # where the walk starts
    dist = np.clip(v[:, None] * (t[None] - start[:, None]), 0.0, stop[:, None])  # Shape: (P, F)
    xy = s_pos[:, None] + w[:, None] * dist[..., None]
    walking = (t[None] > start[:, None]) & (dist < stop[:, None])
    vel = np.where(walking[..., None], (w * v[:, None])[:, None], 0.0)
    j0 = np.clip(n_obs - 1 - np.round(approach / DT_S).astype(np.int64), 0, len(t) - 1)
    before = t[None] < start[:, None] - 1e-9
    fol = follow[:, None] & before
    if fol.any():
        rows = np.arange(len(v))
        shift = occ[..., :2] - occ[rows, j0][:, None, :2]
        xy = np.where(fol[..., None], s_pos[:, None] + shift, xy)
        vel = np.where(fol[..., None], occ[..., 3:5], vel)
    speed = np.hypot(vel[..., 0], vel[..., 1])
    yaw = np.where(speed > 0.05, np.arctan2(vel[..., 1], vel[..., 0]),
                   np.arctan2(w[:, 1], w[:, 0])[:, None])
    return np.concatenate([xy, yaw[..., None], vel], axis=2)


def _boxes_clear(local, frames, boxes, length, width, margin, skip=None) -> np.ndarray:
    """(P,) bool: box tracks (P, F, 5) of sizes (P,) touch no agent of the window recording
    ``local`` at any frame (grown by ``margin``); ``skip``: (agent, first window frame) pairs
    not tested (the pedestrian may meet the ego's recorded box in the planning window)."""
    rows = slice(local.rows_at(int(frames[0])).start, local.rows_at(int(frames[-1])).stop)
    reach = 0.5 * float(np.hypot(length, width).max()) + margin + 0.5 * float(np.hypot(
        local.length, local.width).max())
    lo = boxes[..., :2].reshape(-1, 2).min(axis=0) - reach
    hi = boxes[..., :2].reshape(-1, 2).max(axis=0) + reach
    row_xy = local.state[rows, :2]
    keep = np.flatnonzero(np.all((row_xy >= lo) & (row_xy <= hi), axis=1)) + rows.start
    j_row = local.frame_ids[keep] - int(frames[0])
    agent = local.agent_index[keep]
    if skip is not None:
        ok_row = ~((agent == skip[0]) & (j_row >= skip[1]))
        keep, j_row, agent = keep[ok_row], j_row[ok_row], agent[ok_row]
    xy, yaw = local.state[keep, :2], local.state[keep, 2]
    r_row = 0.5 * np.hypot(local.length[agent], local.width[agent])
    at = boxes[:, j_row]  # Shape: (P, R, 5)
    d = np.hypot(at[..., 0] - xy[None, :, 0], at[..., 1] - xy[None, :, 1])
    near = d <= (0.5 * np.hypot(length, width) + margin)[:, None] + r_row[None]
    pi, ri = np.nonzero(near)
    bad = np.zeros(len(boxes), bool)
    if len(pi):
        a = agent[ri]
        ov = obb_overlap(at[pi, ri, :2], at[pi, ri, 2], length[pi] + 2 * margin,
                         width[pi] + 2 * margin, xy[ri], yaw[ri], local.length[a],
                         local.width[a])
        bad[pi[ov]] = True
    return ~bad


def forward_sight_lines(ego_states, n_obs: int, ego_length: float):
    """(start (n_obs, 2), end (n_obs, 2)): the ego's forward sight line at each observed frame,
    from its centre to ``VIEW_AHEAD_M`` beyond the front bumper of its recorded box at the
    window's last frame (where it is going). The crossing occluder meets one of them."""
    last = ego_states[-1]
    end = last[:2] + np.array([np.cos(last[2]), np.sin(last[2])]) * (0.5 * ego_length
                                                                      + VIEW_AHEAD_M)
    return ego_states[:n_obs, :2], np.repeat(end[None], n_obs, 0)


def _track_tests(occ, hl, hw, ego_states, ego_size, n_obs, area, xcfg):
    """(T,) bool over occluder tracks (T, F, 5): on the drivable area, crossing the ego's view
    ahead during the observation window, off its path in the planning window; and the counts
    left after each test."""
    L, W = ego_size
    F = ego_states.shape[0]
    counts = {}
    idx = np.arange(len(occ))
    # Off the path: at each planning frame a, clear (by path_margin_m) of the ego's recorded
    # boxes at frames a.. (the part of its path still ahead).
    jp = np.arange(n_obs, F)
    a, b = np.meshgrid(np.arange(len(jp)), np.arange(len(jp)), indexing="ij")
    later = b >= a
    ea, eb = a[later], b[later]
    ego = ego_states[jp[eb]]
    m = xcfg.path_margin_m
    o = occ[:, jp[ea]]  # Shape: (T, pairs, 5)
    reach = np.hypot(hl, hw)[:, None] + m + 0.5 * float(np.hypot(L, W))
    near = np.hypot(o[..., 0] - ego[None, :, 0], o[..., 1] - ego[None, :, 1]) <= reach
    ti, pi = np.nonzero(near)
    ov = np.zeros(near.shape, bool)
    if len(ti):
        ov[ti, pi] = obb_overlap(o[ti, pi, :2], o[ti, pi, 2], 2 * hl[ti] + 2 * m,
                                 2 * hw[ti] + 2 * m, ego[pi, :2], ego[pi, 2], L, W)
    idx = idx[~ov.any(axis=1)]
    counts["off_path"] = len(idx)
    # Crossing the view ahead: at some observed frame the occluder meets the forward sight
    # line (:func:`forward_sight_lines`).
    src, dst = forward_sight_lines(ego_states, n_obs, L)
    oi = occ[idx, :n_obs]
    hit = segments_hit_box(src[None], dst[None], oi[..., :2], oi[..., 2], hl[idx, None],
                           hw[idx, None])
    idx = idx[hit.any(axis=1)]
    counts["crosses_view"] = len(idx)
    if area is not None and len(idx):
        # Every sixth frame and the last here (the re-simulated check tests them all).
        js = np.unique(np.append(np.arange(0, F, 6), F - 1))
        xy = occ[idx][:, js, :2]
        inside = shapely.contains_xy(area, xy[..., 0].ravel(), xy[..., 1].ravel())
        idx = idx[inside.reshape(len(idx), -1).all(axis=1)]
    counts["drivable"] = len(idx)
    return idx, counts


def _near_rows(local, frames, xy, r_box, frame_ok=None):
    """Candidate (box, row) pairs for a static-box test against the window recording ``local``:
    (box index (M,), row (M,), the rows' agents (M,), their window frames (M,)), every pair
    whose centres are within ``r_box`` (N,) + the row's bounding radius and more (a superset:
    the caller keeps its own exact distance test). The rows are grouped by agent and every
    ``_GROUP_FRAMES`` frames and a box meets a group only inside the group's bounding
    rectangle grown by the two radii, so a box is paired with the few rows near it instead of
    every row of the window (the cost of the clearance grids). Boxes with a NaN centre meet
    nothing; ``frame_ok`` (F,) bool: only the rows of those window frames."""
    rows = slice(local.rows_at(int(frames[0])).start, local.rows_at(int(frames[-1])).stop)
    empty = (np.zeros(0, np.int64),) * 4
    ok = ~np.isnan(xy).any(axis=1)
    if not ok.any():
        return empty
    reach = float(r_box[ok].max()) + 0.5 * float(np.hypot(local.length, local.width).max())
    lo, hi = xy[ok].min(axis=0) - reach, xy[ok].max(axis=0) + reach
    row_xy = local.state[rows, :2]
    inside = np.all((row_xy >= lo) & (row_xy <= hi), axis=1)
    if frame_ok is not None:
        inside &= frame_ok[local.frame_ids[rows] - int(frames[0])]
    keep = np.flatnonzero(inside) + rows.start
    if not len(keep):
        return empty
    j_row = local.frame_ids[keep] - int(frames[0])
    agent = local.agent_index[keep]
    r_row = 0.5 * np.hypot(local.length[agent], local.width[agent])
    # Groups: (agent, frame block); rows sorted by group, each group's rectangle.
    gkey = agent * (len(frames) // _GROUP_FRAMES + 1) + j_row // _GROUP_FRAMES
    order = np.argsort(gkey, kind="stable")
    keep, j_row, agent, r_row, gkey = (a[order] for a in (keep, j_row, agent, r_row, gkey))
    starts = np.flatnonzero(np.r_[True, gkey[1:] != gkey[:-1]])
    counts = np.diff(np.r_[starts, len(gkey)])
    gxy = local.state[keep, :2]
    g_lo = np.minimum.reduceat(gxy, starts, axis=0)
    g_hi = np.maximum.reduceat(gxy, starts, axis=0)
    g_r = np.maximum.reduceat(r_row, starts)
    # Boxes sorted by x: each group's x range (grown by the largest radii) is a run of them.
    bi = np.flatnonzero(ok)
    bi = bi[np.argsort(xy[bi, 0], kind="stable")]
    bx = xy[bi, 0]
    r_max = float(r_box[bi].max()) + 1e-6
    a0 = np.searchsorted(bx, g_lo[:, 0] - g_r - r_max, side="left")
    a1 = np.searchsorted(bx, g_hi[:, 0] + g_r + r_max, side="right")
    n_b = a1 - a0
    gi = np.repeat(np.arange(len(starts)), n_b)
    ni = bi[np.repeat(a0, n_b) + np.arange(len(gi)) - np.repeat(np.cumsum(n_b) - n_b, n_b)]
    grow = r_box[ni] + g_r[gi] + 1e-6
    meet = np.all((xy[ni] >= g_lo[gi] - grow[:, None]) & (xy[ni] <= g_hi[gi] + grow[:, None]),
                  axis=1)
    ni, gi = ni[meet], gi[meet]
    if not len(ni):
        return empty
    n_rows = counts[gi]
    box = np.repeat(ni, n_rows)
    first = np.repeat(starts[gi], n_rows)
    offset = np.arange(len(box)) - np.repeat(np.cumsum(n_rows) - n_rows, n_rows)
    r = first + offset  # positions into the sorted rows
    return box, keep[r], agent[r], j_row[r]


#: Rows of one agent over this many window frames form one group of :func:`_near_rows`.
_GROUP_FRAMES = 5


def _static_pairs(local, frames, xy, length, width, margin, need=None):
    """The (box, agent row) pairs of a static-box clearance test whose bounding circles meet:
    (box (M,), row (M,), the row's agent (M,), its window frame (M,)); boxes of centres ``xy``
    (N, 2) and sizes (N,) grown by ``margin`` (:func:`_static_hits` tests them exactly);
    ``need`` (N, F): only the pairs of those (box, frame) cells."""
    r_box = 0.5 * np.hypot(length, width) + margin
    frame_ok = None
    if need is not None:
        xy = np.where(need.any(axis=1)[:, None], xy, np.nan)
        frame_ok = need.any(axis=0)
    ni, row, a, j_row = _near_rows(local, frames, xy, r_box, frame_ok)
    if need is not None and len(ni):
        sel = need[ni, j_row]
        ni, row, a, j_row = ni[sel], row[sel], a[sel], j_row[sel]
    if len(ni):
        r_row = 0.5 * np.hypot(local.length[a], local.width[a])
        d = np.hypot(xy[ni, 0] - local.state[row, 0], xy[ni, 1] - local.state[row, 1])
        near = d <= r_box[ni] + r_row
        ni, row, a, j_row = ni[near], row[near], a[near], j_row[near]
    return ni, row, a, j_row


def _static_hits(local, frames, xy, yaw, length, width, margin, pairs=None, need=None,
                 hits=None) -> np.ndarray:
    """(N, F) bool: the box (centre ``xy`` (N, 2), heading (N,), sizes (N,)) held still, grown
    by ``margin``, overlaps some agent of the window recording ``local`` at window frame j.
    ``pairs``: :func:`_static_pairs` of these boxes when the caller has them; ``need`` (N, F):
    only those (box, frame) cells are tested (the others are left as in ``hits``, False when
    not given)."""
    F = len(frames)
    if hits is None:
        hits = np.zeros((len(xy), F), bool)
    ni, row, a, j_row = (_static_pairs(local, frames, xy, length, width, margin, need)
                         if pairs is None else pairs)
    if need is not None and len(ni):
        sel = need[ni, j_row]
        ni, row, a, j_row = ni[sel], row[sel], a[sel], j_row[sel]
    if len(ni):
        ov = obb_overlap(xy[ni], yaw[ni], length[ni] + 2 * margin, width[ni] + 2 * margin,
                         local.state[row, :2], local.state[row, 2], local.length[a],
                         local.width[a])
        hits[ni[ov], j_row[ov]] = True
    return hits


def _keys(prof, t):
    """Hashable keys of a profile table (N, 6) and times (F,) for the caches below."""
    return (np.ascontiguousarray(prof, np.float64).tobytes(), len(prof),
            np.ascontiguousarray(t, np.float64).tobytes())


@functools.lru_cache(maxsize=16)
def _profile_ds(prof_key: bytes, n_prof: int, t_key: bytes) -> np.ndarray:
    """(N, F) read-only arc displacements of :func:`_profile`, computed once per (profiles,
    times): the gap-timed table is the same for every window."""
    prof = np.frombuffer(prof_key).reshape(n_prof, 6)
    ds = _profile(prof, np.frombuffer(t_key))[0]
    ds.flags.writeable = False
    return ds


@functools.lru_cache(maxsize=16)
def _grid_table(prof_key: bytes, n_prof: int, t_key: bytes, h: float):
    """The profiles' cells on the arc grid of :func:`_gap_timed`, computed once per (profiles,
    times, cell size): (arc positions of the cells (G,), cell of each profile at each frame
    (N, F), the distinct cell sequences (U, F), the sequence of each profile (N,))."""
    ds = _profile_ds(prof_key, n_prof, t_key)  # Shape: (N, F)
    s_lo = np.floor(ds.min() / h) * h
    cells = s_lo + h * np.arange(int(np.ceil((ds.max() - s_lo) / h)) + 1)
    G = len(cells)
    c_idx = np.clip(np.round((ds - s_lo) / h).astype(np.int64), 0, G - 1)  # Shape: (N, F)
    cu, inv = np.unique(c_idx, axis=0, return_inverse=True)
    for a in (cells, c_idx, cu, inv):
        a.flags.writeable = False
    return cells, c_idx, cu, inv.reshape(-1)


def _gap_timed(paths, pose_xy, pose_yaw, lane, hl, hw, prof, t, local, frames, ego_states,
               ego_size, n_obs, area, xcfg) -> np.ndarray:
    """(P, K) indices into ``prof`` (-1: none) of the speed profiles, at most
    ``gap_per_pose`` per occluder pose, first in ``prof``'s order, whose space-time track
    keeps every test of :func:`_track_tests` and :func:`_occluder_clear` on a grid: the
    occluder's box at arc positions ``gap_cell_m`` apart along its path (from its t = 0 pose),
    held at each frame, against the recorded boxes (clear of every agent by ``margin_m``), the
    ego's recorded boxes still ahead in the planning window (``path_margin_m``), the ego's
    forward sight line at the observed frames (met at one or more) and the drivable area. A
    profile keeps a test when its track, rounded to the nearest cell at each frame, keeps it
    on every cell it occupies: the traffic decides when the occluder goes. The sight-line
    test is made only on the cells that profiles clear of everything else occupy."""
    L, W = ego_size
    F = len(t)
    P, K = len(pose_xy), xcfg.gap_per_pose
    cells, c_idx, cu, inv = _grid_table(*_keys(prof, t), float(xcfg.gap_cell_m))
    G = len(cells)
    xy, yaw = _place(paths, pose_xy, pose_yaw, lane, np.broadcast_to(cells, (P, G)))
    xy, yaw = xy.reshape(-1, 2), yaw.reshape(-1)
    hl_c, hw_c = np.repeat(hl, G), np.repeat(hw, G)
    valid = ~np.isnan(yaw)
    if area is not None:
        valid[valid] = shapely.contains_xy(area, xy[valid, 0], xy[valid, 1])
    # Off the ego's path: at planning frame a clear of its recorded boxes at frames a.. .
    m = xcfg.path_margin_m
    ego = ego_states[n_obs:]
    reach = np.hypot(hl_c, hw_c) + m + 0.5 * float(np.hypot(L, W))
    on = np.zeros((len(xy), len(ego)), bool)
    vi = np.flatnonzero(valid)
    # Cells outside the ego's planning boxes' bounding rectangle grown by the reach meet none.
    e_lo, e_hi = ego[:, :2].min(axis=0), ego[:, :2].max(axis=0)
    vi = vi[np.all((xy[vi] >= e_lo - reach[vi, None] - 1e-6)
                   & (xy[vi] <= e_hi + reach[vi, None] + 1e-6), axis=1)]
    sel = np.hypot(xy[vi, None, 0] - ego[None, :, 0], xy[vi, None, 1]
                   - ego[None, :, 1]) <= reach[vi, None]
    ci, bi = np.nonzero(sel)
    ci = vi[ci]
    if len(ci):
        on[ci, bi] = obb_overlap(xy[ci], yaw[ci], 2 * hl_c[ci] + 2 * m, 2 * hw_c[ci] + 2 * m,
                                 ego[bi, :2], ego[bi, 2], L, W)
    blocked = np.flip(np.logical_or.accumulate(np.flip(on, axis=1), axis=1), axis=1)
    free = np.repeat(valid[:, None], F, axis=1)  # on the drivable area
    free[:, n_obs:] &= ~blocked
    # Clear of every recorded agent, tested on the cells still free: every fifth frame (from
    # t = the last) first, for every cell; then the other frames only on the cells that the
    # profiles still clear occupy.
    xy_v = np.where(valid[:, None], xy, np.nan)
    pairs = None  # found per pass, for the (cell, frame) cells it tests
    first = np.arange(F - 1, -1, -5)
    need = np.zeros_like(free)
    need[:, first] = free[:, first]
    hits = _static_hits(local, frames, xy_v, yaw, 2 * hl_c, 2 * hw_c, xcfg.margin_m, pairs,
                        need)
    ok = (free[:, first] & ~hits[:, first]).reshape(P, G, len(first))[
        :, cu[:, first], np.arange(len(first))].all(axis=2)  # Shape: (P, U)
    src, dst = forward_sight_lines(ego_states, n_obs, L)
    tested = np.zeros_like(free)
    tested[:, first] = True
    frames_f, frames_o = np.arange(F), np.arange(n_obs)

    def exact(pi, ui):
        """(len(pi),) bool: profile ui on pose pi's cells keeps every test at every frame."""
        nonlocal hits, tested
        cell = pi[:, None] * G + cu[ui]  # Shape: (tried, F)
        flat = cell * F + frames_f  # into the (cell, frame) arrays, raveled
        need = np.zeros_like(free)
        need.ravel()[flat.ravel()] = True
        need &= free & ~tested
        hits = _static_hits(local, frames, xy_v, yaw, 2 * hl_c, 2 * hw_c, xcfg.margin_m, pairs,
                            need, hits)
        tested |= need
        keep = ~np.take((~free | hits).ravel(), flat).any(axis=1)
        # Meeting the forward sight line at an observed frame, each (cell, frame) once.
        fi = np.flatnonzero(keep)
        if len(fi):
            c_o = cell[fi, :n_obs]
            need = np.zeros((P * G, n_obs), bool)
            need[c_o, frames_o] = True
            ci, ji = np.nonzero(need)
            back = np.zeros((P * G, n_obs), np.int64)
            back[ci, ji] = np.arange(len(ci))
            seg, rel = dst[ji] - src[ji], xy[ci] - src[ji]
            u = np.clip((rel * seg).sum(-1) / np.maximum((seg * seg).sum(-1), 1e-12), 0.0,
                        1.0)
            near = np.hypot(*(rel - u[..., None] * seg).T) <= np.hypot(hl_c[ci], hw_c[ci])
            near &= valid[ci]
            view = np.zeros(len(ci), bool)
            nz = np.flatnonzero(near)
            if len(nz):
                view[nz] = segments_hit_box(src[ji[nz]], dst[ji[nz]], xy[ci[nz]],
                                            yaw[ci[nz]], hl_c[ci[nz]], hw_c[ci[nz]])
            keep[fi] = view[back[c_o, frames_o]].any(axis=1)
        return keep

    # Then, per pose, the first 2 K profiles still standing in the order tried; every profile
    # still standing only on the poses where fewer than K of those pass. The first K that
    # pass are the same as if every profile had been tested.
    cand = ok[:, inv]  # Shape: (P, N)
    rank = np.cumsum(cand, axis=1)
    res = np.zeros_like(cand)
    pi, ni = np.nonzero(cand & (rank <= 2 * K))
    if len(pi):
        res[pi, ni] = exact(pi, inv[ni])
    more = (res.sum(axis=1) < K) & (rank[:, -1] > 2 * K)
    if more.any():
        pi, ui = np.nonzero(ok & more[:, None])
        ok[:] = False
        ok[pi, ui] = exact(pi, ui)
        res[more] = ok[more][:, inv]
    out = np.full((P, K), -1)
    for p in np.flatnonzero(res.any(axis=1)):
        first = np.flatnonzero(res[p])[:K]
        out[p, :len(first)] = first
    return out


def _profile_parameters(row, state_t0) -> dict:
    """The parameters record of one speed profile (:func:`_profile`)."""
    u_in, a_in, t_stop, t_go, a, u = (float(x) for x in row)
    arrives, constant = u_in > 0, t_go <= -0.5 * _NEVER
    kind = ("constant" if constant else "stop_go" if arrives
            else "pull_away" if t_go <= -u / a + 1e-9 else "stand_go")
    return dict(occluder_profile=kind, occluder_speed_mps=u,
                occluder_accel_mps2=0.0 if constant else a,
                occluder_t_go_s=None if constant else round(t_go, 3),
                occluder_arrival_speed_mps=u_in if arrives else None,
                occluder_arrival_decel_mps2=a_in if arrives else None,
                occluder_t_stop_s=round(t_stop, 3) if arrives else None,
                occluder_speed_t0_mps=float(np.hypot(state_t0[3], state_t0[4])))


def _occluder_clear(local, frames, occ, hl, hw, margin):
    """(T,) bool: occluder tracks clear of every agent at every frame (the ego included)."""
    out = np.zeros(len(occ), bool)
    for c0 in range(0, len(occ), 128):
        sl = slice(c0, c0 + 128)
        out[sl] = _boxes_clear(local, frames, occ[sl], 2 * hl[sl], 2 * hw[sl], margin)
    return out


_REASONS = {
    "crossing_path": "an occluder path that crosses the ego's view ahead (lane or straight)",
    "hidden_t0": "the pedestrian hidden from the blocked sensors at t = 0",
    "off_path": "the occluder off the ego's path in the planning window",
    "crosses_view": "the occluder crossing the ego's view ahead during the observation window",
    "drivable": "the occluder on the drivable area",
    "occluder_clear": "the occluder clear of every agent at every frame",
    "hidden": "the pedestrian hidden from the blocked sensors at every observed frame",
    "clearance": "clear of every agent at every frame",
}


def _crossing_passes(recording, roadmap, net, local, sc, frames, n_obs, ego_states, ego_size,
                     ped_size, sensors, helpers, xcfg, rng, straight, range_m=50.0, memo=None):
    """Placements of one kind (lane or straight) that pass every geometric test, in the seeded
    order, at most ``max_checks``: (list of (occ, ped, size, type, params), counts per test).
    ``memo``: a dict kept between the first search and the rescue of one (blinded sensor, kind):
    the lane paths and the gap-timed profiles, found once for up to ``memo["K"]`` profiles a
    pose (the first ``gap_per_pose`` of them are those a search for that many finds)."""
    F = len(frames)
    n_plan = F - n_obs
    L, W = ego_size
    counts = {k: 0 for k in _REASONS}
    sizes = np.asarray(xcfg.occluder_sizes_m)
    ks = [k for k in xcfg.conflict_steps if 1 <= k <= n_plan]
    if not ks:
        return [], counts
    x_max = 0.5 * L + max(float(np.linalg.norm(ego_states[n_obs - 1 + k, :2]
                                              - ego_states[n_obs - 1, :2])) for k in ks)
    poses = _occluder_poses(net, ego_states, n_obs, ego_size, x_max, xcfg, straight)
    if poses is None or not len(poses[0]):
        return [], counts
    o_xy, o_yaw, o_side, o_lane, o_si = poses
    counts["crossing_path"] = len(o_xy)
    t = np.arange(-(n_obs - 1), n_plan + 1) * DT_S
    area = drivable_with_shoulder(roadmap) if roadmap is not None and len(roadmap.lanelets) \
        else None
    # Stage 1, t = 0 only: every (occluder pose, pedestrian walk on its side) pair; corner by
    # corner, each on the pairs still standing.
    peds = _pedestrians(ego_states, n_obs, n_plan, ego_size, ped_size, xcfg)
    poses_live = np.arange(len(o_xy))
    pair_q, pair_side, pair_ip = [], [], []
    for side, pk in peds.items():
        qo = poses_live[o_side[poses_live] == side]
        if not len(qo):
            continue
        io, ip = np.repeat(qo, len(pk["k"])), np.tile(np.arange(len(pk["k"])), len(qo))
        yaw_u = np.arctan2(pk["w"][:, 1], pk["w"][:, 0])  # Shape: (walks,)
        corners = box_corners(pk["p_0"], yaw_u, ped_size, ped_size)  # Shape: (walks, 4, 2)
        phl, phw = 0.5 * sizes[o_si[io], 0], 0.5 * sizes[o_si[io], 1]
        live = np.arange(len(io))
        for s in sensors:
            for c in range(4):
                if len(live):
                    live = live[segments_hit_box(s[n_obs - 1][None], corners[ip[live], c],
                                                 o_xy[io[live]], o_yaw[io[live]], phl[live],
                                                 phw[live])]
        if len(live):
            live = live[~obb_overlap(o_xy[io[live]], o_yaw[io[live]],
                                     2 * phl[live] + 2 * xcfg.margin_m,
                                     2 * phw[live] + 2 * xcfg.margin_m, pk["p_0"][ip[live]],
                                     yaw_u[ip[live]], ped_size, ped_size)]
        pair_q.append(io[live]), pair_ip.append(ip[live])
        pair_side.append(np.full(len(live), side))
    pair_q = np.concatenate(pair_q) if pair_q else np.zeros(0, np.int64)
    counts["hidden_t0"] = len(pair_q)
    if not len(pair_q):
        return [], counts
    pair_side, pair_ip = np.concatenate(pair_side), np.concatenate(pair_ip)
    # Stage 2: the tracks (pose x speed profile) of the poses that hide some pedestrian at t = 0,
    # and the tests that need no pedestrian.
    poses_t0 = np.unique(pair_q)
    fixed = _fixed_profiles(xcfg)
    gap = _gap_profile_rows(xcfg, n_obs) if xcfg.gap_timing else np.zeros((0, 6))
    ds_f = _profile_ds(*_keys(fixed, t))
    ds_all = np.concatenate([ds_f, _profile_ds(*_keys(gap, t))])
    if memo is not None and "pick" in memo and np.array_equal(memo["poses"], poses_t0):
        paths, pick_all = memo["paths"], memo["pick"]
    else:
        paths = _lane_paths(net, o_lane[poses_t0], -float(ds_all[:, 0].min()) + 1.0,
                            float(ds_all[:, -1].max()) + 1.0, rng,
                            (-float(ds_f[:, 0].min()) + 1.0, float(ds_f[:, -1].max()) + 1.0))
        pick_all = None
        if len(gap):
            # Per pose, the profiles timed to the gaps in the recorded traffic.
            k_all = max(xcfg.gap_per_pose, memo.get("K", 0) if memo is not None else 0)
            pick_all = _gap_timed(paths, o_xy[poses_t0], o_yaw[poses_t0], o_lane[poses_t0],
                                  0.5 * sizes[o_si[poses_t0], 0], 0.5 * sizes[o_si[poses_t0], 1],
                                  gap, t, local, frames, ego_states, ego_size, n_obs, area,
                                  dataclasses.replace(xcfg, gap_per_pose=k_all))
        if memo is not None:
            memo.update(poses=poses_t0, paths=paths, pick=pick_all)
    tq = np.repeat(poses_t0, len(fixed))
    tp = np.tile(fixed, (len(poses_t0), 1))
    if len(gap):
        pick = pick_all[:, :xcfg.gap_per_pose]
        pi, ki = np.nonzero(pick >= 0)
        gq, gp = poses_t0[pi], gap[pick[pi, ki]]
        counts["gap_full"] = int((pick >= 0).all(axis=1).sum())  # poses that kept K profiles
        if xcfg.gap_first:
            tq, tp = np.concatenate([gq, tq]), np.concatenate([gp, tp])
        else:
            tq, tp = np.concatenate([tq, gq]), np.concatenate([tp, gp])
    occ = _occluder_tracks(paths, o_xy[tq], o_yaw[tq], o_lane[tq], tp, t)
    good = np.flatnonzero(~np.isnan(occ).any(axis=(1, 2)))
    occ, tq, tp = occ[good], tq[good], tp[good]
    hl, hw = 0.5 * sizes[o_si[tq], 0], 0.5 * sizes[o_si[tq], 1]
    keep, c = _track_tests(occ, hl, hw, ego_states, ego_size, n_obs, area, xcfg)
    counts.update(c)
    if len(keep):
        keep = keep[_occluder_clear(local, frames, occ[keep], hl[keep], hw[keep],
                                    xcfg.margin_m)]
    counts["occluder_clear"] = len(keep)
    if not len(keep):
        return [], counts
    occ, tq, tp, hl, hw = occ[keep], tq[keep], tp[keep], hl[keep], hw[keep]
    alive = np.isin(pair_q, tq)
    pair_q, pair_side, pair_ip = pair_q[alive], pair_side[alive], pair_ip[alive]
    # Stage 3: each pair with every track of its pose, gait and approach (longer approaches
    # first, each in the seeded order), built and tested in chunks until enough pass.
    by_track = np.argsort(tq, kind="stable")  # tracks grouped by pose, in index order
    t_first = np.searchsorted(tq[by_track], pair_q)
    n_tr = np.searchsorted(tq[by_track], pair_q, side="right") - t_first
    e_pair = np.repeat(np.arange(len(pair_q)), n_tr)
    e_tr = by_track[np.repeat(t_first, n_tr) + np.arange(len(e_pair))
                    - np.repeat(np.cumsum(n_tr) - n_tr, n_tr)]
    max_follow = max(xcfg.pedestrian_speeds_mps) + 1e-9
    n_g = len(xcfg.gaits)
    blocks = []
    for approach in xcfg.approach_s:
        j = n_obs - 1 - round(approach / DT_S)
        can_follow = (approach < (n_obs - 1) * DT_S
                      and np.hypot(occ[:, j, 3], occ[:, j, 4]) <= max_follow)
        allowed = np.stack([np.ones(len(e_tr), bool) if gait == "wait"
                            else np.asarray(can_follow, bool)[e_tr] if np.ndim(can_follow)
                            else np.full(len(e_tr), bool(can_follow)) for gait in xcfg.gaits],
                           axis=1).ravel()
        flat = np.flatnonzero(allowed)  # (pair-track, gait) in the nested order
        flat = flat[rng.permutation(len(flat))]
        blocks.append((e_pair[flat // n_g], e_tr[flat // n_g],
                       np.array([g == "follow" for g in xcfg.gaits], bool)[flat % n_g],
                       np.full(len(flat), float(approach))))
    x_pair, x_tr, x_follow, x_app = (np.concatenate([b[i] for b in blocks]) for i in range(4))
    walk_key = ("k", "v", "beta", "w", "p_k", "p_0", "stop")
    sides = list(peds)
    all_walks = {key: np.concatenate([peds[s][key] for s in sides]) for key in walk_key}
    n_walks = len(peds[sides[0]]["k"])  # the same walks on either side
    walk_of = pair_ip + np.where(pair_side == sides[0], 0, n_walks)  # into all_walks
    passing: list = []
    ego_local = local.index_of(sc.ego_id)
    bounds = [0]
    while bounds[-1] < min(len(x_pair), xcfg.chunk * xcfg.max_chunks):
        bounds.append(bounds[-1] + (xcfg.chunk // 3 if len(bounds) == 1 else xcfg.chunk))
    counts["unexplored"] = max(0, len(x_pair) - bounds[-1])  # beyond the last chunk
    for c0, c1 in itertools.pairwise(bounds):
        sel = slice(c0, min(c1, len(x_pair)))
        side = pair_side[x_pair[sel]]
        tr = x_tr[sel]
        follow = x_follow[sel]
        approach = x_app[sel]
        pk = {key: all_walks[key][walk_of[x_pair[sel]]] for key in walk_key}
        oc = occ[tr]
        ped = _pedestrian_tracks(pk, oc, t, n_obs, approach, follow)
        idx = np.flatnonzero(_hidden(sensors, oc, ped, np.arange(n_obs - 1), ped_size, hl[tr],
                                     hw[tr]))
        counts["hidden"] += len(idx)
        if len(idx):
            ps = np.full(len(idx), ped_size)
            clear = _boxes_clear(local, frames, ped[idx], ps, ps, xcfg.margin_m,
                                 skip=(ego_local, n_obs))
            clear &= ~obb_overlap(oc[idx, :, :2], oc[idx, :, 2], 2 * hl[tr[idx], None],
                                  2 * hw[tr[idx], None], ped[idx, :, :2], ped[idx, :, 2],
                                  ped_size, ped_size).any(axis=1)
            idx = idx[clear]
        counts["clearance"] += len(idx)
        for g in idx:
            si = int(o_si[tq[tr[g]]])
            q = int(tq[tr[g]])
            prm = dict(
                family="crossing", method="constructive",
                occluder_path="lane" if o_lane[q] >= 0 else "straight",
                conflict_step=int(pk["k"][g]), side=float(side[g]),
                **_profile_parameters(tp[tr[g]], oc[g, n_obs - 1]),
                pedestrian_speed_mps=float(pk["v"][g]),
                walk_angle_deg=float(np.rad2deg(pk["beta"][g])),
                approach_s=float(approach[g]), gait="follow" if follow[g] else "wait",
                crossing_angle_deg=float(np.rad2deg(abs(_wrap(
                    o_yaw[q] - ego_states[n_obs - 1, 2])))),
            )
            passing.append((oc[g], ped[g], tuple(float(x) for x in sizes[si]),
                            xcfg.occluder_types[si], prm))
        if len(passing) >= xcfg.max_checks:
            break
    if helpers and passing:
        # Placements that some helping supporter, in lidar range, sees past the occluder at some
        # observed frame (every fifth, t = 0 first) go first.
        js = np.arange(n_obs - 1, -1, -5)
        h_xy = []
        for a in helpers:
            fa, sa = recording.track(a)
            h_xy.append(sa[np.searchsorted(fa, frames[:n_obs]), :2])

        passing = passing[: 2 * xcfg.max_checks]
        o = np.stack([pl[0][:n_obs] for pl in passing])
        p = np.stack([pl[1][:n_obs] for pl in passing])
        phl = np.array([0.5 * pl[2][0] for pl in passing])
        phw = np.array([0.5 * pl[2][1] for pl in passing])
        helped = np.zeros(len(passing), bool)
        c = box_corners(p[:, js, :2], p[:, js, 2], ped_size, ped_size)  # Shape: (P, J, 4, 2)
        oj = o[:, js]
        for h in h_xy:
            near = np.linalg.norm(h[js][None] - p[:, js, :2], axis=2) < range_m  # Shape: (P, J)
            hid = segments_hit_box(h[js][None, :, None, :], c, oj[:, :, None, :2],
                                   oj[:, :, None, 2], phl[:, None, None],
                                   phw[:, None, None]).all(axis=2)
            helped |= (near & ~hid).any(axis=1)
        order = np.argsort(~helped, kind="stable")  # helped ones first
        passing = [passing[i] for i in order]
    return passing[: xcfg.max_checks], counts


def _placement_key(pl) -> bytes:
    """Identity of a placement (occluder, pedestrian, size, type, parameters): its two tracks."""
    return np.ascontiguousarray(pl[0]).tobytes() + np.ascontiguousarray(pl[1]).tobytes()


def _sight_free(src, dst, boxes_xy, boxes_yaw, boxes_hl, boxes_hw) -> np.ndarray:
    """(...) bool: segments ``src`` -> ``dst`` (..., 2) that meet none of the boxes (B,)."""
    if not len(boxes_xy):
        return np.ones(np.broadcast(src[..., 0], dst[..., 0]).shape, bool)
    hit = segments_hit_box(src[..., None, :], dst[..., None, :], boxes_xy, boxes_yaw, boxes_hl,
                           boxes_hw)
    return ~hit.any(axis=-1)


def _rescue_order(local, roadmap, ego_local, frame0, n_obs, frames, ego_size, ped_size, pool,
                  helpers, range_m, cand_cfg):
    """The placements of ``pool`` worth a re-simulation, best first: those whose occluder stays
    on the drivable area at every frame and whose pedestrian meets some candidate of the ego
    (the re-simulated ``occluder_on_drivable_area`` and ``pedestrian_collides``, exact), those
    that some helper (agent indices of ``local``) sees at an observed frame first: a sight line
    from it to the pedestrian's centre or a corner, within lidar range, that crosses no other
    box (the occluder, the ego, every recorded agent), at every second observed frame; an
    estimate of the lidar's view, which the re-simulation decides."""
    from cobev.geometry import se2_matrix, transform_poses
    from cobev.scenarios.candidates import make_candidates

    occ = np.stack([pl[0] for pl in pool])  # Shape: (M, F, 5)
    ped = np.stack([pl[1] for pl in pool])
    ohl = np.array([0.5 * pl[2][0] for pl in pool])
    ohw = np.array([0.5 * pl[2][1] for pl in pool])
    ok = np.ones(len(pool), bool)
    if roadmap is not None and len(roadmap.lanelets):
        area = drivable_with_shoulder(roadmap)
        ok &= shapely.contains_xy(area, occ[..., 0].ravel(), occ[..., 1].ravel()).reshape(
            len(pool), -1).all(axis=1)
    # The pedestrian against the ego's candidates at the planning steps.
    st = local.state_at(ego_local, int(frame0))
    cands = transform_poses(se2_matrix(*st[:3]), make_candidates(float(np.hypot(st[3], st[4])),
                                                                 cand_cfg))  # (N, T, 3)
    p_plan = ped[:, n_obs:n_obs + cands.shape[1]]  # Shape: (M, T, 5)
    L, W = ego_size
    ov = obb_overlap(cands[None, :, :, :2], cands[None, :, :, 2], L, W,
                     p_plan[:, None, :, :2], p_plan[:, None, :, 2], ped_size, ped_size)
    ok &= ov.any(axis=(1, 2))
    keep = np.flatnonzero(ok)
    if not len(keep):
        return []
    seen = np.zeros(len(keep), bool)
    js = np.arange(n_obs - 1, -1, -2)
    pk, o = ped[keep][:, js], occ[keep][:, js]
    pts = np.concatenate([pk[:, :, None, :2], box_corners(pk[..., :2], pk[..., 2], ped_size,
                                                          ped_size)], axis=2)  # (K, J, 5, 2)
    for h in helpers:
        fa, sa = local.track(h)
        h_xy = sa[np.searchsorted(fa, frames[js]), :2]
        for jj, j in enumerate(js):
            rows = local.rows_at(int(frames[j]))
            ag, sr = local.agent_index[rows], local.state[rows]
            other = ag != h
            src, dst = h_xy[jj], pts[:, jj]  # Shape: (2,), (K, 5, 2)
            free = np.linalg.norm(dst - src, axis=-1) <= range_m
            free &= ~segments_hit_box(src, dst, o[:, jj, None, :2], o[:, jj, None, 2],
                                      ohl[keep, None], ohw[keep, None])
            free &= _sight_free(src, dst, sr[other, :2], sr[other, 2],
                                0.5 * local.length[ag[other]], 0.5 * local.width[ag[other]])
            seen |= free.any(axis=1)
    order = np.argsort(~seen, kind="stable")
    return [pool[i] for i in keep[order]]


def _sensors_and_helpers(recording, sc, blocked, ego_states, frames, n_obs):
    """The sensors the crossing occluder must blind (the ego's observed positions, and those of
    the supporter ``blocked`` unless None) and the supporters left to see the pedestrian."""
    sensors = [ego_states[:n_obs, :2]]
    if blocked is not None:
        fs, ss = recording.track(blocked)
        sensors.append(ss[np.searchsorted(fs, frames[:n_obs]), :2])
    return sensors, [int(a) for a in sc.comm if int(a) != blocked]


def _rescue(recording, roadmap, net, local, sc, frames, n_obs, ego_states, ego_size, ped_size,
            blindable, blocks, seed, resimulated, where, sim_cfg, cand_cfg, wcfg, xcfg, widen,
            memos=None):
    """A second search where every placement of the first failed (``CrossingConfig.rescue``):
    more gap-timed profiles per pose and more chunks give a pool of placements that pass the
    geometry; those not re-simulated yet that pass the cheap forms of the re-simulated checks
    (:func:`_rescue_order`) are re-simulated, helper-visible ones first, at most
    ``max_checks``. Its own seeded stream (``"crossing-rescue"``); only the (blinded sensor,
    lanes / straight) searches flagged in ``widen`` are repeated, on the lane paths and
    gap-timed profiles the first search found (``memos``). None when none passes."""
    wide = dataclasses.replace(xcfg, gap_per_pose=xcfg.rescue_per_pose,
                               max_chunks=xcfg.rescue_chunks, max_checks=xcfg.rescue_pool)
    rng = scenario_rng(seed, sc.key, "crossing-rescue")
    ego_local = local.index_of(sc.ego_id)
    for blocked in blindable:
        sensors, helpers = _sensors_and_helpers(recording, sc, blocked, ego_states, frames, n_obs)
        local_helpers = [local.index_of(recording.track_ids[a]) for a in helpers]
        for straight in (False, True):
            if not widen[2 * blindable.index(blocked) + straight]:
                continue
            pool, _ = _crossing_passes(
                recording, roadmap, net, local, sc, frames, n_obs, ego_states, ego_size,
                ped_size, sensors, helpers, wide, rng, straight, sim_cfg.lidar.range_m,
                (memos or {}).get((blindable.index(blocked), straight)))
            pool = [pl for pl in pool if _placement_key(pl) not in resimulated]
            if not pool:
                continue
            order = _rescue_order(local, roadmap, ego_local, sc.frame0, n_obs, frames,
                                  ego_size, ped_size, pool, local_helpers,
                                  sim_cfg.lidar.range_m, cand_cfg)
            if not order:
                continue
            for _, _, _, _, prm in order:
                prm.update(blocks=blocks, blocked_supporter=None if blocked is None
                           else str(recording.track_ids[blocked]), rescue=True)
            resimulated.update(_placement_key(pl) for pl in order[:xcfg.max_checks])
            try:
                return resimulate_first(recording, roadmap, local, sc, order, helpers, seed,
                                        len(order), xcfg.max_checks, where, sim_cfg, cand_cfg,
                                        wcfg)
            except AugmentationError:
                continue
    return None


def construct_crossing(
    recording: Recording,
    roadmap: RoadMap | None,
    scenario: Scenario,
    blocks: str = "ego",
    seed: int = 0,
    sim_cfg: SimConfig = _SIM,
    cand_cfg: CandidateConfig = _CAND,
    wcfg: WindowConfig = _WIN,
    xcfg: CrossingConfig = _XCFG,
) -> Augmentation:
    """The crossing family's occluder + pedestrian (module docstring); ``seed`` orders the
    placements that pass the geometric tests (the twin's own seed, see :func:`make_twin`).

    Raises:
        AugmentationError: no placement passes (the message says which test left none).
    """
    from cobev.scenarios.lanes import lane_net

    if blocks not in ("ego", "supporter"):
        raise AugmentationError(f"blocks must be 'ego' or 'supporter', got {blocks!r}")
    sc = scenario
    where = f"target {sc.ego_id} at frame0 {sc.frame0} of {recording.scene}/{recording.name}"
    frames = np.asarray(sc.frames)
    n_obs = len(sc.obs_frames)
    fr_t, st_t = recording.track(sc.ego)
    pos = np.searchsorted(fr_t, frames)
    if np.any(pos >= len(fr_t)) or not np.array_equal(fr_t[np.minimum(pos, len(fr_t) - 1)], frames):
        raise AugmentationError(f"no augmentation for {where}: the ego leaves the window",
                                "ego_leaves")
    ego_states = st_t[pos]
    if blocks == "supporter" and len(sc.comm) < 2:
        raise AugmentationError(
            f"no augmentation for {where}: the 'supporter' variant needs two supporters (one "
            f"blocked, one that sees the danger); this window has {len(sc.comm)}",
            "two_supporters", supporters=len(sc.comm))
    local = window_recording(recording, int(frames[0]), int(frames[-1]))
    ego_size = (float(recording.length[sc.ego]), float(recording.width[sc.ego]))
    ped_size = float(sim_cfg.pedestrian_size_m)
    net = None
    if roadmap is not None and len(roadmap.lanelets):
        try:
            net = lane_net(roadmap)
        except ValueError:
            net = None
    rng = scenario_rng(seed, sc.key, "crossing")
    blindable = [None]
    if blocks == "supporter":
        rng_s = scenario_rng(seed, sc.key, "blocked-supporter")
        blindable = [int(a) for a in np.asarray(sc.comm)[rng_s.permutation(len(sc.comm))]]
    tried: list[dict] = []
    last_error = None
    resimulated: set[bytes] = set()  # the placements re-simulated, for the rescue to skip
    memos: dict = {}  # per (blinded sensor, lanes / straight), shared with the rescue
    k_memo = max(xcfg.gap_per_pose, xcfg.rescue_per_pose) if xcfg.rescue else 0
    for blocked in blindable:
        sensors, helpers = _sensors_and_helpers(recording, sc, blocked, ego_states, frames, n_obs)
        for straight in (False, True):  # lanes first; straight crossings where none passes
            memo = memos.setdefault((blindable.index(blocked), straight), {"K": k_memo})
            passing, counts = _crossing_passes(
                recording, roadmap, net, local, sc, frames, n_obs, ego_states, ego_size,
                ped_size, sensors, helpers, xcfg, rng, straight, sim_cfg.lidar.range_m, memo)
            tried.append(counts)
            if not passing:
                continue
            for _, _, _, _, prm in passing:
                prm.update(blocks=blocks, blocked_supporter=None if blocked is None
                           else str(recording.track_ids[blocked]))
            resimulated.update(_placement_key(pl) for pl in passing[:xcfg.max_checks])
            try:
                return resimulate_first(recording, roadmap, local, sc, passing, helpers, seed,
                                        len(passing), xcfg.max_checks, where, sim_cfg, cand_cfg,
                                        wcfg)
            except AugmentationError as err:
                last_error = err
    # The rescue can only help where the first search had something to widen: placements that
    # passed the geometry or were left untested (more chunks, more re-simulations), or a pose
    # that kept as many gap-timed profiles as it may (more profiles per pose).
    widen = [bool(c["clearance"] or c.get("unexplored", 0) or c.get("gap_full", 0))
             for c in tried]  # per (blinded sensor, lanes / straight) tried above
    if xcfg.rescue and any(widen):
        found = _rescue(recording, roadmap, net, local, sc, frames, n_obs, ego_states, ego_size,
                        ped_size, blindable, blocks, seed, resimulated, where, sim_cfg, cand_cfg,
                        wcfg, xcfg, widen, memos)
        if found is not None:
            return found
    if last_error is not None:
        raise last_error
    # The test that removed the last placements, over lane and straight tries together.
    total = {k: sum(c[k] for c in tried) for k in _REASONS}
    last = next((k for k in _REASONS if total[k] == 0), "clearance")
    raise AugmentationError(
        f"no augmentation for {where}: of {total['crossing_path']} crossing occluder poses "
        f"(lanes, then straight crossings) none keeps {_REASONS[last]}", f"geometry:{last}",
        placements=total["crossing_path"])
