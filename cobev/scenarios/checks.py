"""Checks of an augmentation by re-simulation, and validation of augmentation requests.

An augmentation passes when every check in ``augment.REQUIRED_CHECKS`` is True; the other
checks are informative (DESIGN.md section 4: seen = at least one lidar ray hit).
"""

from __future__ import annotations

import numpy as np
import shapely

from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.scenarios.augment import Augmentation, AugmentationError, apply_augmentation
from cobev.scenarios.candidates import CandidateConfig
from cobev.scenarios.collisions import obb_overlap
from cobev.scenarios.identify import scenario_collisions
from cobev.scenarios.windows import Scenario, WindowConfig, window_frames
from cobev.sensing import seen_during

_SIM = SimConfig()
_CAND = CandidateConfig()
_WIN = WindowConfig()


def drivable_with_shoulder(roadmap: RoadMap):
    """The map's drivable area grown by 1 m (a truck may use the shoulder), prepared, computed
    once per map."""
    area = roadmap.__dict__.get("_cobev_drivable_1m")
    if area is None:
        area = roadmap.drivable_area.buffer(1.0)
        shapely.prepare(area)
        roadmap.__dict__["_cobev_drivable_1m"] = area  # beside its cached drivable_area
    return area


def target_scenario(
    recording: Recording, target_id: str, frame0: int, wcfg: WindowConfig = _WIN
) -> Scenario:
    """The target's window (no supporters), validating the request with clear errors."""
    try:
        target = recording.index_of(target_id)
    except KeyError as err:
        raise AugmentationError(str(err.args[0])) from None
    obs, plan = window_frames(int(frame0), wcfg)
    f0, f1 = recording.frame_range
    if obs[0] < f0 or plan[-1] > f1:
        raise AugmentationError(
            f"frame0 {frame0} is outside recording {recording.scene}/{recording.name}: its window "
            f"{int(obs[0])}..{int(plan[-1])} must lie in frames {f0}..{f1}"
        )
    if recording.is_pedestrian[target]:
        raise AugmentationError(f"target {target_id} is a pedestrian/bicycle, not a vehicle")
    if not recording.present_throughout(int(obs[0]), int(plan[-1]))[target]:
        raise AugmentationError(
            f"target {target_id} is not present throughout frames {int(obs[0])}..{int(plan[-1])} "
            f"of {recording.scene}/{recording.name}"
        )
    return Scenario(recording.scene, recording.name, int(frame0), target, str(target_id), (), (),
                    obs, plan)


def check_augmentation(
    recording: Recording, aug: Augmentation, roadmap: RoadMap | None = None,
    sim_cfg: SimConfig = _SIM, cand_cfg: CandidateConfig = _CAND,
    wcfg: WindowConfig = _WIN, margin_m: float = 0.0, applied: Recording | None = None,
) -> dict:
    """Re-simulate ``recording`` + ``aug`` and report the checks (bool or float values).

    ``pedestrian_unseen_by_target``: no ray of the target hits it at any observation frame;
    ``pedestrian_collides``/``n_candidates_hit_pedestrian``: target candidates overlapping it;
    ``spawn_clear``: added boxes overlap no existing agent at their first frame;
    ``occluder_clear_of_target``: never overlaps the target; ``occluder_on_drivable_area``: its
    centre stays within 1 m of the map's drivable area (True without a map);
    ``avoidable``: at least one target candidate collides with nothing (``n_candidates_free``), so
    the danger can be escaped by ranking, the question Table 1 asks;
    ``occluder_clear_all_frames``: the occluder overlaps no agent at any frame (a plausible path);
    ``pedestrian_clear_all_frames``: the same for the pedestrian (informative).
    ``applied``: ``apply_augmentation(recording, aug)`` when the caller has it already.
    """
    sc = target_scenario(recording, aug.target_id, aug.frame0, wcfg)
    rec = apply_augmentation(recording, aug) if applied is None else applied
    checks: dict = {}
    ped = rec.index_of(aug.pedestrian_id) if aug.pedestrian_id else None
    occ = rec.index_of(aug.occluder_id) if aug.occluder_id else None
    seen = seen_during(rec, sc.ego, sc.obs_frames, sim_cfg.lidar)
    col = scenario_collisions(rec, sc, cand_cfg)
    if ped is not None:
        checks["pedestrian_unseen_by_target"] = bool(not seen[ped])
        k = np.flatnonzero(col.agents == ped)
        n_hit = int(col.collides[:, k[0]].sum()) if k.size else 0
        checks["pedestrian_collides"] = n_hit > 0
        checks["n_candidates_hit_pedestrian"] = float(n_hit)
        v = np.hypot(aug.pedestrian_state[:, 3], aug.pedestrian_state[:, 4])
        checks["pedestrian_max_speed_mps"] = float(v.max()) if len(v) else 0.0
    # Avoidable: some candidate collides with nothing, so a better ranking could escape.
    free = ~col.candidate_collides
    checks["avoidable"] = bool(free.any())
    checks["n_candidates_free"] = float(free.sum())
    if occ is not None:
        checks["occluder_seen_by_target"] = bool(seen[occ])
    spawn, target_clear, all_clear = True, True, {}
    for who, idx, frames in (("occluder", occ, aug.occluder_frames),
                             ("pedestrian", ped, aug.pedestrian_frames)):
        if idx is None or len(frames) == 0:
            all_clear[f"{who}_clear_all_frames"] = True  # nothing added: nothing to hit
            continue
        # Every row of the added track's frames at once: its box against every other box.
        f0, f1 = int(frames[0]), int(frames[-1])
        rows = slice(rec.rows_at(f0).start, rec.rows_at(f1).stop)
        agent, fr = rec.agent_index[rows], rec.frame_ids[rows]
        st = rec.state[rows]
        mine = agent == idx
        me_at = np.full(f1 - f0 + 1, -1)
        me_at[fr[mine] - f0] = np.flatnonzero(mine)
        other = ~mine & (me_at[fr - f0] >= 0)
        k = np.flatnonzero(other)
        me = me_at[fr[k] - f0]
        ov = obb_overlap(st[me, :2], st[me, 2], rec.length[idx] + 2 * margin_m,
                         rec.width[idx] + 2 * margin_m, st[k, :2], st[k, 2],
                         rec.length[agent[k]], rec.width[agent[k]])
        hit_agents, hit_frames = agent[k][ov], fr[k][ov]
        if who == "occluder" and np.any(hit_agents == sc.ego):
            target_clear = False
        if hit_agents.size and np.any(hit_frames == f0):
            spawn = False
        all_clear[f"{who}_clear_all_frames"] = not hit_agents.size
    checks["spawn_clear"] = spawn
    checks["occluder_clear_of_target"] = target_clear
    on_road = True
    if roadmap is not None and occ is not None and len(roadmap.lanelets):
        area = drivable_with_shoulder(roadmap)
        xy = aug.occluder_state[:, :2]
        on_road = bool(np.all(shapely.contains_xy(area, xy[:, 0], xy[:, 1])))
    checks["occluder_on_drivable_area"] = on_road
    checks.update(all_clear)
    return checks
