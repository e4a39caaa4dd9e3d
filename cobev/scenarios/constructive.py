"""Adversarial augmentations built by geometry (paper section "Augment"), not by rejection sampling:
the ``parallel`` occluder family (the default ``crossing`` family and the one entry point of twins,
``make_twin``, are in :mod:`cobev.scenarios.twins`; both share :func:`resimulate_first`).

The pedestrian meets the path the ego would drive, its recorded future: at a planning step k it
stands just ahead of the ego's recorded front bumper, overlapping the recorded box by
``overlap_m`` across, having walked in from side sigma at a constant speed since
``t = -approach_s`` (1.5 s by default, so that a forecaster that extrapolates what it saw, the
CNN or ``cv``, can predict the crossing from the last observed frames; ``approach_s = 0`` is the
unforecastable dart-out, kept as a fallback), and it stops on the path's centre line. Every
candidate that is at or near the recorded position at step k or later hits it (the keep-going
plans the blind ego prefers on an empty road); the ones that brake before it do not, so the
danger is avoidable by ranking (the ``avoidable`` check).

The occluder is a truck beside the ego's recorded path at step k, parallel to it, its inner edge
``lateral_gap_m`` beyond the ego's box, its front just short of the pedestrian's crossing line
(the classic pedestrian stepping out in front of a stopped or slow truck, the Euro NCAP
obstructed-pedestrian layout). During the observation window the truck moves at a constant
speed along its heading and the pedestrian walks with it, hidden behind its front; in the
planning window the truck keeps going and the pedestrian steps out. The truck stays beside the
path, parallel to it: it does not cross in front of the ego (that is the ``crossing`` family),
and every straight candidate has the same clearance to it.

Variants (``blocks``): ``"ego"`` (the paper's reading: the truck blocks the ego) or
``"supporter"`` (it also blocks one communication-enabled agent, the first in a seeded order
that some placement blinds too, so only the *right* supporter can warn the ego: selection
matters).

Construction: every combination of the discrete parameters in :class:`ConstructiveConfig` is
placed in closed form (a few hundred placements), and each is tested analytically and
vectorised: every sight line from each blocked sensor to the pedestrian's four corners at every
observation frame must cross the truck's box (a convex occluder that cuts the lines to the
corners hides the whole convex pedestrian); neither added box may touch any agent (the ego
during observation) at any frame; the truck stays on the drivable area (1 m tolerance). The
placements that pass are tried in a seeded order with one re-simulation each
(``check_augmentation`` plus "a supporter that is not blocked sees the pedestrian at some
observed frame", the truth forecaster's rule for what an agent knows),
at most ``max_checks`` times. When nothing passes, the error says which constraint removed the
last placements.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass

import numpy as np
import shapely

from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.geometry import box_corners
from cobev.scenarios.augment import REQUIRED_CHECKS, Augmentation, AugmentationError, free_ids
from cobev.scenarios.candidates import CandidateConfig
from cobev.scenarios.checks import drivable_with_shoulder
from cobev.scenarios.collisions import obb_overlap
from cobev.scenarios.windows import Scenario, WindowConfig

DT_S = 0.1


@dataclass(frozen=True)
class ConstructiveConfig:
    """The discrete placements tried.

    Attributes:
        occluder_size_m: (length, width) of the occluder being placed.
        occluder_sizes_m: sizes tried in turn (a truck, then a van where a truck has no room).
        conflict_steps: planning steps (1-based) at which the pedestrian meets the recorded box.
        lateral_gaps_m: gap between the ego's recorded box and the truck's inner edge.
        front_gaps_m: gap between the truck's front and the pedestrian, along the path.
        hide_depths_m: how far beyond the truck's inner edge the pedestrian waits (centre).
        occluder_speeds_mps: truck speeds along its heading (0: stopped), tried in this order.
        approach_s: how long before t = 0 the pedestrian starts walking towards the path (0:
            it darts out at t = 0); longer approaches are preferred.
        pedestrian_speed_mps: (min, max) walking speed into the path.
        overlap_m: how far the pedestrian reaches into the recorded box at step k, across.
        min_ego_speed_mps: slower egos are not eligible (no path to threaten).
        margin_m: clearance between added boxes and every agent at every frame.
        max_checks: re-simulations tried before giving up.
    """

    occluder_size_m: tuple[float, float] = (10.0, 2.5)
    occluder_sizes_m: tuple[tuple[float, float], ...] = ((10.0, 2.5), (6.0, 2.2))
    conflict_steps: tuple[int, ...] = (5, 6, 7, 8, 9, 10, 4, 3)
    lateral_gaps_m: tuple[float, ...] = (0.5, 1.0, 1.8, 2.8, 4.0)
    front_gaps_m: tuple[float, ...] = (0.2, 0.8)
    hide_depths_m: tuple[float, ...] = (0.8, 1.4)
    occluder_speeds_mps: tuple[float, ...] = (3.0, 1.5, 0.0)
    approach_s: tuple[float, ...] = (1.5, 0.0)
    pedestrian_speed_mps: tuple[float, float] = (0.8, 3.0)
    overlap_m: float = 0.3
    min_ego_speed_mps: float = 2.0
    margin_m: float = 0.2
    max_checks: int = 4


_SIM = SimConfig()
_CAND = CandidateConfig()
_WIN = WindowConfig()
_CON = ConstructiveConfig()


def segments_hit_box(p0, p1, centre, yaw, hl, hw) -> np.ndarray:
    """(...) bool: does segment p0 -> p1 (..., 2) meet the box (centre (..., 2), yaw (...))?
    Slab test in the box frame; every argument broadcasts. A segment (nearly) parallel to a
    slab (``|d| < 1e-12``) meets it where its start lies inside the slab."""
    c, s = np.cos(yaw), np.sin(yaw)

    def local(p):
        d = p - centre
        return d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c

    (ax, ay), (bx, by) = local(p0), local(p1)
    tmin = tmax = None
    with np.errstate(divide="ignore", invalid="ignore"):
        for a, b, h in ((ax, bx, hl), (ay, by, hw)):
            d = b - a
            t1, t2 = (-h - a) / d, (h - a) / d
            lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
            flat = np.abs(d) < 1e-12
            if flat.any():
                inside = np.abs(a) <= h
                lo = np.where(flat, np.where(inside, -np.inf, np.inf), lo)
                hi = np.where(flat, np.where(inside, np.inf, -np.inf), hi)
            if tmin is None:
                tmin, tmax = np.maximum(lo, 0.0), np.minimum(hi, 1.0)
            else:
                tmin, tmax = np.maximum(tmin, lo), np.minimum(tmax, hi)
    return tmin <= tmax


def _placements(ego_states, k_steps, n_obs, ego_size, ped_size, ccfg):
    """Every parameter combination placed in closed form.

    Returns a dict of arrays over placements P: ``occ`` (P, F, 5) and ``ped`` (P, F, 5) world
    states over the window's F frames, and the parameters.
    """
    L, W = ego_size
    occ_l, occ_w = ccfg.occluder_size_m
    combos = np.array(list(itertools.product(
        k_steps, (1.0, -1.0), ccfg.lateral_gaps_m, ccfg.front_gaps_m, ccfg.hide_depths_m,
        ccfg.occluder_speeds_mps, ccfg.approach_s)), dtype=np.float64)
    lat_k = 0.5 * W + 0.5 * ped_size - ccfg.overlap_m  # reaches overlap_m into the box
    v_all = (0.5 * W + combos[:, 2] + combos[:, 4] - lat_k) / (combos[:, 0] * DT_S)
    lo, hi = ccfg.pedestrian_speed_mps
    combos = combos[(v_all >= lo) & (v_all <= hi)]  # walking speeds within bounds only
    k, side, gap, front, depth, u, approach = combos.T
    ki = k.astype(np.int64)
    pose_k = ego_states[n_obs - 1 + ki]  # Shape: (P, 5) the recorded ego at step k
    e = np.stack([np.cos(pose_k[:, 2]), np.sin(pose_k[:, 2])], axis=1)
    n = np.stack([-e[:, 1], e[:, 0]], axis=1) * side[:, None]
    x_ped = 0.5 * L  # crossing line: the recorded front bumper at step k
    inner = 0.5 * W + gap
    lat0 = inner + depth  # where it waits at t = 0, behind the truck's front
    v_ped = (lat0 - lat_k) / (ki * DT_S)
    occ_c0 = (pose_k[:, :2] + e * (x_ped - 0.5 * ped_size - front - 0.5 * occ_l)[:, None]
              + n * (inner + 0.5 * occ_w)[:, None])  # truck centre at t = 0
    ped_0 = pose_k[:, :2] + e * x_ped + n * lat0[:, None]
    t = np.arange(-(n_obs - 1), ego_states.shape[0] - n_obs + 1) * DT_S  # Shape: (F,)
    move = e[:, None, :] * (u[:, None] * t)[..., None]  # Shape: (P, F, 2)
    occ_xy = occ_c0[:, None] + move
    # The pedestrian walks with the truck until t = -approach_s, then straight towards the
    # path at one speed (approach_s > 0: a forecaster that extrapolates what it saw in the last
    # observed frames can predict the crossing; 0: it darts out at t = 0). It stops on the
    # path's centre line (frozen in the lane: every later candidate through it collides).
    start = -approach[:, None]  # Shape: (P, 1) when it starts walking towards the path
    across = np.minimum(v_ped[:, None] * np.maximum(t[None], start), lat0[:, None])
    before = t[None] <= start  # still walking with the truck
    # Shape: (P, F, 2): with the truck up to the start, then across (from where it stood).
    walk = np.where(before[..., None], move + (-n[:, None, :] * across[..., None]),
                    (e[:, None, :] * (u[:, None] * start)[..., None])
                    - n[:, None, :] * across[..., None])
    ped_xy = ped_0[:, None] + walk
    walking = ~before & (across < lat0[:, None])  # Shape: (P, F)
    ped_vel = np.where(before[..., None], (e * u[:, None])[:, None],
                       np.where(walking[..., None], (-n * v_ped[:, None])[:, None], 0.0))
    f = len(t)
    occ = np.concatenate([occ_xy, np.repeat(pose_k[:, None, 2:3], f, 1),
                          np.repeat((e * u[:, None])[:, None], f, 1)], axis=2)
    ped_yaw = np.arctan2(ped_vel[..., 1], ped_vel[..., 0])
    ped_yaw = np.where(np.hypot(ped_vel[..., 0], ped_vel[..., 1]) > 0.05, ped_yaw,
                       np.arctan2(-n[:, 1], -n[:, 0])[:, None])
    ped = np.concatenate([ped_xy, ped_yaw[..., None], ped_vel], axis=2)
    params = dict(conflict_step=ki, side=side, lateral_gap_m=gap, front_gap_m=front,
                  hide_depth_m=depth, occluder_speed_mps=u, pedestrian_speed_mps=v_ped,
                  approach=approach)
    return occ, ped, params


def _hidden_from(sensors, occ, ped, n_obs, ped_size, occ_size, last_only=False) -> np.ndarray:
    """(P,) bool: every sight line from every sensor (S, n_obs, 2) to the pedestrian's corners
    crosses the truck at every observation frame (at t = 0 only with ``last_only``). Frames are
    tested last first (the closest view), then the rest on the placements still standing."""
    occ_l, occ_w = occ_size
    ok = np.ones(occ.shape[0], bool)
    stages = (np.array([n_obs - 1]),) if last_only else (np.array([n_obs - 1]),
                                                         np.arange(n_obs - 1))
    for frames in stages:
        live = np.flatnonzero(ok)
        if not len(live) or not len(frames):
            continue
        o, p = occ[live][:, frames], ped[live][:, frames]
        c = box_corners(p[..., :2], p[..., 2], ped_size, ped_size)  # Shape: (P, F, 4, 2)
        hid = np.ones(len(live), bool)
        for s in sensors:  # Shape: (n_obs, 2)
            hit = segments_hit_box(s[frames][None, :, None, :], c, o[:, :, None, :2],
                                   o[:, :, None, 2], 0.5 * occ_l, 0.5 * occ_w)
            hid &= hit.all(axis=(1, 2))
        ok[live[~hid]] = False
    return ok


def _clear_of_agents(recording, frames, occ, ped, ego, n_obs, ped_size, ccfg) -> np.ndarray:
    """(P,) bool: the added boxes touch no agent at any frame (nor the ego while observing;
    the pedestrian may touch the ego's recorded box in the planning window, that is the threat).

    One vectorised test over every (placement, row) pair of the window whose bounding circles
    meet; ``recording`` should be the window itself (``window_recording``), so rows = boxes.
    """
    m = ccfg.margin_m
    occ_l, occ_w = ccfg.occluder_size_m
    rows = slice(recording.rows_at(int(frames[0])).start, recording.rows_at(int(frames[-1])).stop)
    # Only rows inside the bounding box of every added box (grown by the largest reach) matter.
    both = np.concatenate([occ[..., :2].reshape(-1, 2), ped[..., :2].reshape(-1, 2)])
    reach = 0.5 * np.hypot(occ_l, occ_w) + m + 0.5 * float(np.hypot(
        recording.length, recording.width).max())
    lo, hi = both.min(axis=0) - reach, both.max(axis=0) + reach
    row_xy = recording.state[rows, :2]
    keep = np.flatnonzero(np.all((row_xy >= lo) & (row_xy <= hi), axis=1)) + rows.start
    j_row = recording.frame_ids[keep] - int(frames[0])  # Shape: (R,) window frame of each row
    xy, yaw = recording.state[keep, :2], recording.state[keep, 2]
    agent = recording.agent_index[keep]
    r_row = 0.5 * np.hypot(recording.length[agent], recording.width[agent])
    bad = np.zeros(occ.shape[0], bool)
    for added, (al, aw), skip in (
        (occ, (occ_l, occ_w), np.zeros(len(agent), bool)),
        (ped, (ped_size, ped_size), (agent == ego) & (j_row >= n_obs)),
    ):
        at = added[:, j_row]  # Shape: (P, R, 5) the added box at each row's frame
        d = np.hypot(at[..., 0] - xy[None, :, 0], at[..., 1] - xy[None, :, 1])
        near = (d <= 0.5 * np.hypot(al, aw) + m + r_row[None]) & ~skip[None]
        pi, ri = np.nonzero(near)
        if len(pi):
            a = agent[ri]
            ov = obb_overlap(at[pi, ri, :2], at[pi, ri, 2], al + 2 * m, aw + 2 * m, xy[ri],
                             yaw[ri], recording.length[a], recording.width[a])
            bad[pi[ov]] = True
    # The two added boxes must not touch each other either.
    bad |= obb_overlap(occ[..., :2], occ[..., 2], occ_l, occ_w, ped[..., :2], ped[..., 2],
                       ped_size, ped_size).any(axis=1)
    return ~bad


def twin_seed(seed: int, scene: str, recording: str, frame0: int, ego_id: str) -> int:
    """The twin seed rule, defined in :func:`cobev.scenarios.twins.twin_seed` (kept here for
    older imports)."""
    from cobev.scenarios.twins import twin_seed as rule

    return rule(seed, scene, recording, frame0, ego_id)


def window_recording(recording: Recording, first: int, last: int) -> Recording:
    """The rows of frames ``first..last`` and only the agents present there (a small recording
    to re-simulate one window on; agent indices change, track ids do not)."""
    rows = slice(recording.rows_at(int(first)).start, recording.rows_at(int(last)).stop)
    ai = recording.agent_index[rows]
    keep, new = np.unique(ai, return_inverse=True)  # monotone: (frame, agent) order is kept
    return Recording(
        recording.scene, recording.name, recording.track_ids[keep],
        recording.agent_types[keep], recording.length[keep], recording.width[keep],
        recording.is_pedestrian[keep], recording.frame_ids[rows].copy(),
        new.astype(np.int64), recording.state[rows].copy(),
    )


#: The geometric tests of ``_geometric_passes`` (its reason keys) -> ``AugmentationError``
#: constraint names.
_TEST_KEYS = {
    "a walking speed within bounds": "walking_speed",
    "hidden from the blocked sensors at every observed frame": "hidden",
    "the truck on the drivable area": "drivable",
    "clear of every agent at every frame": "clearance",
}


def _geometric_passes(ccfg, recording, roadmap, sc, local, frames, n_obs, ego_states, ego_size,
                      ped_size, k_steps, sensors, helpers, rng):
    """Placements of one occluder size that pass every geometric test, in the seeded order
    (placements that some helping supporter can see past first), at most ``max_checks``.

    Returns (occ, ped, params, order, reason): reason maps each test to the placements left.
    """
    occ, ped, params = _placements(ego_states, k_steps, n_obs, ego_size, ped_size, ccfg)
    reason = {"a walking speed within bounds": len(occ)}  # _placements keeps only those
    idx = np.arange(len(occ))
    hid = _hidden_from(sensors, occ, ped, n_obs, ped_size, ccfg.occluder_size_m)
    idx = idx[hid]
    reason["hidden from the blocked sensors at every observed frame"] = len(idx)
    if roadmap is not None and len(roadmap.lanelets) and len(idx):
        area = drivable_with_shoulder(roadmap)
        inside = shapely.contains_xy(area, occ[idx, :, 0].ravel(), occ[idx, :, 1].ravel())
        idx = idx[inside.reshape(len(idx), -1).all(axis=1)]
        reason["the truck on the drivable area"] = len(idx)
    order = idx[rng.permutation(len(idx))]  # the seed orders every geometric pass
    if helpers and len(order):
        # Placements where some helping supporter's sight lines at t = 0 miss the truck first.
        blocked_all = np.ones(len(order), bool)
        for a in helpers:
            h = np.repeat(recording.state_at(a, int(sc.frame0))[None, :2], n_obs, 0)
            blocked_all &= _hidden_from([h], occ[order], ped[order], n_obs, ped_size,
                                        ccfg.occluder_size_m, last_only=True)
        order = np.concatenate([order[~blocked_all], order[blocked_all]])
    # Clearance is the dearest test: run it in the seeded order until enough placements pass.
    passing: list[int] = []
    ego_local = local.index_of(sc.ego_id)
    for start in range(0, len(order), 32):
        chunk = order[start:start + 32]
        clear = _clear_of_agents(local, frames, occ[chunk], ped[chunk], ego_local, n_obs,
                                 ped_size, ccfg)
        passing.extend(chunk[clear].tolist())
        if len(passing) >= ccfg.max_checks:
            break
    reason["clear of every agent at every frame"] = len(passing)
    return occ, ped, params, np.asarray(passing, dtype=np.int64), reason


def construct_augmentation(
    recording: Recording,
    roadmap: RoadMap | None,
    scenario: Scenario,
    blocks: str = "ego",
    seed: int = 0,
    sim_cfg: SimConfig = _SIM,
    cand_cfg: CandidateConfig = _CAND,
    wcfg: WindowConfig = _WIN,
    ccfg: ConstructiveConfig = _CON,
) -> Augmentation:
    """An occluder + pedestrian that hide a danger on ``scenario``'s ego's recorded path.

    Args:
        recording, roadmap: the data (the map keeps the truck on the drivable area).
        scenario: the ego, its window and its available supporters (``scenario.comm``).
        blocks: ``"ego"`` or ``"supporter"`` (module docstring).
        seed: orders the placements that pass the geometric tests.

    Raises:
        AugmentationError: the window is not eligible (ego too slow or absent, no supporter for
            the ``"supporter"`` variant) or no placement passes; the message says why.
    """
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
    ego_states = st_t[pos]  # Shape: (F, 5)
    local = window_recording(recording, int(frames[0]), int(frames[-1]))  # re-simulated window
    speed0 = float(np.hypot(*ego_states[n_obs - 1, 3:5]))
    if speed0 < ccfg.min_ego_speed_mps:
        raise AugmentationError(
            f"no augmentation for {where}: the ego drives {speed0:.1f} m/s, below "
            f"{ccfg.min_ego_speed_mps:.1f} m/s, so there is no path ahead to put a pedestrian on",
            "ego_too_slow", speed_mps=speed0, min_speed_mps=float(ccfg.min_ego_speed_mps))
    if blocks == "supporter" and len(sc.comm) < 2:
        raise AugmentationError(
            f"no augmentation for {where}: the 'supporter' variant needs two supporters (one "
            f"blocked, one that sees the danger); this window has {len(sc.comm)}",
            "two_supporters", supporters=len(sc.comm))
    ego_size = (float(recording.length[sc.ego]), float(recording.width[sc.ego]))
    ped_size = float(sim_cfg.pedestrian_size_m)
    k_steps = [k for k in ccfg.conflict_steps if 1 <= k <= len(sc.plan_frames)]
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, int(sc.frame0),
                                                        sc.ego]))
    # Who the occluder blinds: the ego, or the ego and one supporter (tried in a seeded order,
    # the first that some placement blinds as well).
    blindable = [None]
    if blocks == "supporter":
        rng_s = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0xB10C]))
        blindable = [int(a) for a in np.asarray(sc.comm)[rng_s.permutation(len(sc.comm))]]
    tried = []
    found = None
    for blocked_sup in blindable:
        sensors = [ego_states[:n_obs, :2]]
        if blocked_sup is not None:
            fs, ss = recording.track(blocked_sup)
            sensors.append(ss[np.searchsorted(fs, frames[:n_obs]), :2])
        helpers = [int(a) for a in sc.comm if int(a) != blocked_sup]
        geo = dict(recording=recording, roadmap=roadmap, sc=sc, local=local, frames=frames,
                   n_obs=n_obs, ego_states=ego_states, ego_size=ego_size, ped_size=ped_size,
                   k_steps=k_steps, sensors=sensors, helpers=helpers, rng=rng)
        # The truck first, a smaller van where it has no room; for each, the longest approach
        # first (the dart-out only where no approach passes).
        for size, approach in itertools.product(ccfg.occluder_sizes_m, ccfg.approach_s):
            size_cfg = dataclasses.replace(ccfg, occluder_size_m=tuple(size),
                                           approach_s=(approach,))
            occ, ped, params, order, reason = _geometric_passes(size_cfg, **geo)
            tried.append(reason)
            if len(order):
                found = (size_cfg, occ, ped, params, order, blocked_sup, helpers)
                break
        if found is not None:
            break
    if found is None:
        n_total = sum(next(iter(r.values())) for r in tried)
        last = next((k for k, n in tried[0].items() if n == 0), "a placement")
        raise AugmentationError(
            f"no augmentation for {where}: of {n_total} placements (occluder sizes, gaits and "
            f"blinded sensors) none keeps {last}", f"geometry:{_TEST_KEYS.get(last, 'placement')}",
            placements=n_total)
    ccfg, occ, ped, params, order, blocked_sup, helpers = found

    def tries():
        for p in order[: ccfg.max_checks]:
            prm = {k: (float(v[p]) if k != "conflict_step" else int(v[p]))
                   for k, v in params.items()}
            prm["approach_s"] = prm.pop("approach")
            prm.update(family="parallel", method="constructive", blocks=blocks,
                       blocked_supporter=None if blocked_sup is None
                       else str(recording.track_ids[blocked_sup]))
            yield occ[p], ped[p], tuple(ccfg.occluder_size_m), "truck", prm

    return resimulate_first(recording, roadmap, local, sc, tries(), helpers, seed, len(order),
                            ccfg.max_checks, where, sim_cfg, cand_cfg, wcfg)


def resimulate_first(recording, roadmap, local, sc, placements, helpers, seed, n_passing,
                     max_checks, where, sim_cfg=_SIM, cand_cfg=_CAND, wcfg=_WIN) -> Augmentation:
    """The first of ``placements`` (an iterable of (occluder (F, 5), pedestrian (F, 5),
    occluder size, occluder type, parameters), already in the seeded order, at most
    ``max_checks`` of them) whose re-simulated checks pass: ``check_augmentation`` on the
    window ``local`` plus, when the window has ``helpers`` (supporters not blinded), "one of
    them sees the pedestrian at some observed frame".

    Raises:
        AugmentationError: every one tried failed a check (the message names the commonest).
    """
    from cobev.scenarios.augment import apply_augmentation
    from cobev.scenarios.checks import check_augmentation
    from cobev.sensing import seen_during

    frames = np.asarray(sc.frames)
    n_obs = len(sc.obs_frames)
    occ_id, ped_id = free_ids(recording)
    ped_size = float(sim_cfg.pedestrian_size_m)
    failed: dict[str, int] = {}
    n_tried = 0
    for tries, (occ, ped, size, occ_type, prm) in enumerate(placements, start=1):
        if tries > max_checks:
            break
        n_tried = tries
        aug = Augmentation(
            target_id=sc.ego_id, frame0=int(sc.frame0), occluder_id=occ_id, pedestrian_id=ped_id,
            occluder_frames=frames, occluder_state=occ, occluder_size=tuple(size),
            occluder_type=occ_type, pedestrian_frames=frames, pedestrian_state=ped,
            pedestrian_size_m=ped_size, kind="adversarial", parameters=prm, seed=int(seed),
            attempts=tries,
        )
        rec2 = apply_augmentation(local, aug)
        checks = check_augmentation(local, aug, roadmap, sim_cfg, cand_cfg, wcfg, applied=rec2)
        ped_i = rec2.index_of(ped_id)
        local_helpers = np.array([rec2.index_of(recording.track_ids[a]) for a in helpers],
                                 np.int64)
        # Any observed frame (the truth forecaster's rule): the last five first, where a
        # helper that sees it mostly does, the rest only when those do not.
        seen = any(seen_during(rec2, int(h), part, sim_cfg.lidar)[ped_i]
                   for h in local_helpers for part in (frames[max(0, n_obs - 5):n_obs],
                                                       frames[:max(0, n_obs - 5)]) if len(part))
        checks["pedestrian_seen_by_supporter"] = bool(seen)
        aug = aug.with_checks(checks)
        # A supporter that sees the danger is required when the window has one to ask.
        need = (*REQUIRED_CHECKS, "pedestrian_seen_by_supporter") if helpers else REQUIRED_CHECKS
        bad = [c for c in need if not checks.get(c, False)]
        if not bad:
            return aug
        for c in bad:
            failed[c] = failed.get(c, 0) + 1
    top = max(failed, key=failed.get)
    raise AugmentationError(
        f"no augmentation for {where}: {n_passing} placements pass the geometry, but the "
        f"re-simulated check '{top}' failed on the {n_tried} tried",
        f"check:{top}", placements=n_passing, tried=n_tried)
