"""Synthetic INTERACTION-style scenes: a four-way intersection, a roundabout and a merge.

``generate_scene(name, seed, duration_s) -> (Recording, RoadMap)`` runs the traffic model of
:mod:`cobev.data.synthetic.traffic` on a preset of :mod:`cobev.data.synthetic.presets`;
``write_synthetic_root(out, seed)`` writes every preset as an INTERACTION v1.0 data root that
:class:`cobev.data.DataRoot` reads back. Deterministic given the seed. See README.md here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from cobev.data.interaction import velocity_yaw
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.data.synthetic import presets
from cobev.data.synthetic.paths import Layout, build_tables
from cobev.data.synthetic.traffic import box_overlaps, simulate

#: Scene names, as they appear in a written data root.
SCENES = ("SYN_Intersection", "SYN_Roundabout", "SYN_Merge")
_PRESETS = {
    "SYN_Intersection": presets.intersection,
    "SYN_Roundabout": presets.roundabout,
    "SYN_Merge": presets.merge,
}
#: Size given to pedestrians (the CSVs carry none; matches ``SimConfig.pedestrian_size_m``).
PEDESTRIAN_SIZE_M = 1.0


def layout(name: str) -> Layout:
    """The preset layout (map, routes, spawns, crossings, parked vehicles) of scene ``name``."""
    try:
        return _PRESETS[name]()
    except KeyError:
        raise KeyError(f"unknown synthetic scene {name!r}; choose one of {SCENES}") from None


def generate_scene(name: str, seed: int = 0, duration_s: float = 120.0,
                   rate_scale: float = 1.0) -> tuple[Recording, RoadMap]:
    """Simulate ``duration_s`` seconds (10 Hz, frames 1..10*duration_s) of traffic on a preset.

    The presets' traffic is tuned towards the real INTERACTION locations (``realism.py``);
    ``rate_scale`` multiplies every spawn rate (e.g. 2.5 for congested stress scenes with 40+
    agents in a frame, as the sensing benchmark wants; 1.0 = the preset).

    Values are rounded to the dataset's precision (3 decimals), and pedestrian yaw is derived
    from velocity exactly as the loader does, so the written and re-read recording is identical.

    Returns:
        (recording with scene = ``name`` and name = ``"000"``, the scene's RoadMap).
    """
    if not duration_s >= 0.1:
        raise ValueError(f"duration_s must be >= 0.1, got {duration_s}")
    if not rate_scale > 0:
        raise ValueError(f"rate_scale must be > 0, got {rate_scale}")
    lay = layout(name)
    if rate_scale != 1.0:
        lay = dataclasses.replace(lay, spawns=tuple(
            dataclasses.replace(g, rate_per_s=g.rate_per_s * rate_scale) for g in lay.spawns))
    agents, frames, agent, state = simulate(lay, build_tables(lay), seed, duration_s)
    _, types, length, width, is_ped = (np.array(col) for col in zip(*agents, strict=True))
    # Keep agents present in the recorded frames; number them by first appearance.
    first = np.full(len(agents), np.iinfo(np.int64).max)
    np.minimum.at(first, agent, frames)
    keep = np.nonzero(first < np.iinfo(np.int64).max)[0]
    keep = keep[np.lexsort((keep, first[keep]))]
    new_index = np.full(len(agents), -1)
    new_index[keep] = np.arange(len(keep))
    agent, types, length, width = new_index[agent], types[keep], length[keep], width[keep]
    is_ped = is_ped[keep].astype(bool)
    track_ids = np.empty(len(keep), dtype=object)
    track_ids[~is_ped] = [str(k + 1) for k in range(int((~is_ped).sum()))]
    track_ids[is_ped] = [f"P{k + 1}" for k in range(int(is_ped.sum()))]
    length = np.where(is_ped, PEDESTRIAN_SIZE_M, np.round(length.astype(float), 3))
    width = np.where(is_ped, PEDESTRIAN_SIZE_M, np.round(width.astype(float), 3))
    state = np.round(state, 3)
    state[:, 2] = np.clip(np.round(np.angle(np.exp(1j * state[:, 2])), 3), -3.141, 3.141)
    rec = Recording.from_rows(name, "000", track_ids, types, length, width, is_ped.astype(bool),
                              frames, agent, state)
    return _pedestrian_yaw(rec), lay.roadmap


def _pedestrian_yaw(rec: Recording) -> Recording:
    """Replace pedestrian yaw by the loader's velocity-derived heading."""
    ped_rows = np.nonzero(rec.is_pedestrian[rec.agent_index])[0]
    if ped_rows.size == 0:
        return rec
    order = ped_rows[np.lexsort((rec.frame_ids[ped_rows], rec.agent_index[ped_rows]))]
    a = rec.agent_index[order]
    new_track = np.concatenate([[True], a[1:] != a[:-1]])
    state = rec.state.copy()
    state[order, 2] = velocity_yaw(state[order, 3], state[order, 4], new_track)
    return Recording(rec.scene, rec.name, rec.track_ids, rec.agent_types, rec.length, rec.width,
                     rec.is_pedestrian, rec.frame_ids.copy(), rec.agent_index.copy(), state)


def write_synthetic_root(out: str | Path, seed: int = 0, duration_s: float = 120.0,
                         scenes=SCENES) -> Path:
    """Write ``scenes`` as an INTERACTION v1.0 data root at ``out``.

    Layout: ``out/maps/<scene>.osm_xy`` and
    ``out/recorded_trackfiles/<scene>/{vehicle,pedestrian}_tracks_000.csv``. Existing files are
    replaced. Returns ``out``.
    """
    from cobev.data.writer import write_map, write_recording

    out = Path(out)
    (out / "maps").mkdir(parents=True, exist_ok=True)
    for name in scenes:
        rec, roadmap = generate_scene(name, seed, duration_s)
        write_map(roadmap, out / "maps" / f"{name}.osm_xy", overwrite=True)
        write_recording(rec, out, overwrite=True)
    return out


__all__ = ["SCENES", "box_overlaps", "generate_scene", "layout", "write_synthetic_root"]
