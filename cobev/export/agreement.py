"""Does commonroad-drivability-checker's collision checker agree with cobev's collision label on
an exported window? The proof that the export is faithful (issue 22).

cobev's label (:func:`cobev.scenarios.identify.scenario_collisions`, DESIGN.md section 4): a
candidate collides when, at some planning step t = 1..10, the ego's true box (its recorded
length and width, centred on the candidate pose, along its yaw) overlaps the true box of any
other agent present at frame frame0 + t (vehicles, pedestrians with their square footprint, a
twin's occluder and pedestrian; the ego itself excluded; touching counts). The same question
put to the checker, from the files alone:

- the obstacles: every dynamic obstacle of the scenario ``<stem>.xml`` as read back by
  commonroad-io, in ``create_collision_checker`` (a time-variant rectangle per obstacle, the
  exported boxes and states);
- the ego: the candidate's solution ``<stem>.candidates/candidate_NN.xml`` as read back by
  commonroad-io, its states at steps 30..39 (t = 1..10; the initial state at step 29 is t = 0,
  which cobev does not test), as a time-variant rectangle of the ego's length and width (from
  the sidecar: CommonRoad's planning problem carries no vehicle size);
- collides = ``checker.collide(ego)``, which compares the two only at common time steps, as
  cobev compares step t with frame frame0 + t.

Every disagreement is reported with the candidate, both sides' colliding track ids and steps,
and the smallest separation of the boxes involved (:func:`_gap_m`: a touching contact has 0).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cobev.geometry import box_corners


@dataclass(frozen=True, eq=False)
class Agreement:
    """The checker against cobev on one exported window.

    Attributes:
        stem: the window's file stem.
        cobev: (N,) bool, cobev's label per candidate (from the sidecar).
        checker: (N,) bool, the drivability checker's verdict per candidate.
        disagreements: one dict per candidate where they differ: ``candidate``, ``cobev`` and
            ``checker`` (track ids each side finds), ``steps`` (t of each contact the checker
            finds), ``gap_m`` (smallest box separation over those pairs and steps).
        seconds: reading the files and checking every candidate.
    """

    stem: str
    cobev: np.ndarray
    checker: np.ndarray
    disagreements: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def n_candidates(self) -> int:
        return int(len(self.cobev))

    @property
    def agree(self) -> bool:
        return not self.disagreements


def _ego_object(states: list, k0: int, length: float, width: float):
    """The ego's time-variant rectangle over the solution states after step ``k0``."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.trajectory import Trajectory
    from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import (
        create_collision_object,
    )

    after = [s for s in states if s.time_step > k0]
    pred = TrajectoryPrediction(Trajectory(k0 + 1, after), Rectangle(length, width))
    return create_collision_object(pred), after


def _gap_m(ego_state, length: float, width: float, obstacle, step: int) -> float:
    """Separation (metres, 0 when overlapping or touching) of the ego's box and an obstacle's at
    one time step, by the polygon distance of their corners (shapely)."""
    from shapely.geometry import Polygon

    st = obstacle.state_at_time(step)
    if st is None:
        return float("inf")
    a = box_corners(np.asarray(ego_state.position), np.asarray(ego_state.orientation),
                    np.asarray(length), np.asarray(width))
    shape = obstacle.obstacle_shape
    b = box_corners(np.asarray(st.position), np.asarray(st.orientation),
                    np.asarray(shape.length), np.asarray(shape.width))
    return float(Polygon(a).distance(Polygon(b)))


def check_exported(xml_path: str | Path) -> Agreement:
    """Check every candidate of an exported window against the checker (module docstring).

    Raises:
        ValueError: a file is missing or commonroad-io cannot read it.
    """
    from commonroad_dc.collision.collision_detection.pycrcc_collision_dispatch import (
        create_collision_checker,
        create_collision_object,
    )

    from cobev.export.commonroad import read_back, read_solution

    t0 = time.perf_counter()
    xml_path = Path(xml_path)
    stem = xml_path.name[: -len(".xml")]
    side_path = xml_path.with_name(f"{stem}.cobev.json")
    try:
        side = json.loads(side_path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{side_path}: cannot read the export's sidecar: {exc}") from None
    scenario, _ = read_back(xml_path)
    k0 = int(side["time_step_of_frame0"])
    length, width = float(side["ego"]["length_m"]), float(side["ego"]["width_m"])
    track_of = {int(k): v["track_id"] for k, v in side["obstacles"].items()}
    cc = create_collision_checker(scenario)
    cobev = np.asarray(side["candidates"]["collides"], dtype=bool)
    verdict = np.zeros(len(cobev), dtype=bool)
    out = []
    for n, name in enumerate(side["candidates"]["files"]):
        sol = read_solution(xml_path.parent / name)
        traj = sol.planning_problem_solutions[0].trajectory
        ego, after = _ego_object(traj.state_list, k0, length, width)
        verdict[n] = bool(cc.collide(ego))
        if verdict[n] == cobev[n]:
            continue
        hits, steps, gaps = set(), set(), []
        for obs in scenario.dynamic_obstacles:
            if not create_collision_object(obs).collide(ego):
                continue
            hits.add(track_of.get(obs.obstacle_id, str(obs.obstacle_id)))
            for st in after:
                gap = _gap_m(st, length, width, obs, st.time_step)
                if gap < 1e-6:
                    steps.add(st.time_step - k0)
                gaps.append(gap)
        mine = side["candidates"]["colliders"][n]
        if not hits:  # the checker finds nothing: how close were cobev's colliders?
            for obs in scenario.dynamic_obstacles:
                if track_of.get(obs.obstacle_id) in mine:
                    gaps += [_gap_m(st, length, width, obs, st.time_step) for st in after]
        out.append({"candidate": n, "cobev": mine, "checker": sorted(hits),
                    "steps": sorted(steps), "gap_m": min(gaps) if gaps else None})
    return Agreement(stem, cobev, verdict, out, time.perf_counter() - t0)
