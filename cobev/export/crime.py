"""Criticality measures of commonroad-crime for a window: extra columns of ``criticality.csv``.

The measures are computed on a CommonRoad scene of the planning window: time step 0 is frame0
(t = 0), steps 1..10 the planning frames; the ego is a dynamic obstacle with its *recorded*
states, every other agent present at frame0 and within :data:`RADIUS_M` of the ego another
(its recorded states, its true box); the map's lanelet network (:mod:`cobev.export.lanelets`).
Evaluated at time step 0, against each of those agents, and summarised per window:

- ``crime_dce_m`` (float, metres): the smallest distance of closest encounter (crime's ``DCE``:
  the polygon distance of the two boxes, minimised over the time steps crime evaluates, t = 0 ..
  0.9 s: it iterates as many steps as the ego's trajectory holds states after the initial one);
  0 when the recorded boxes touch or overlap. ``crime_dce_agent`` (str): that agent's track id
  (on a tie, the agent met first, then the smaller track id).
- ``crime_ttce_s`` (float, seconds): crime's ``TTCE`` (time to that closest encounter) with
  ``crime_dce_agent``.
- ``crime_ttc_s`` (float, seconds): the smallest finite time-to-collision (crime's ``TTC``: a
  constant-acceleration model along the ego's lanelet, against the agents on its lane), ``inf``
  when no agent has one (the common case off a shared lane). ``crime_ttc_agent`` (str): the
  agent, ``""`` when ``inf``.
- ``crime_note`` (str): ``""`` when computed; otherwise why the other columns are empty: the
  extra is not installed, the row was not computed (not critical, see :func:`crime_columns`),
  or what crime raised (e.g. the ego is on no lanelet at t = 0: crime needs one to build its
  curvilinear frame).

Tried and left out (``benchmarks/bench_commonroad.py``, 425 window-agent pairs of 60 windows of
the six real locations: ``benchmarks/results/commonroad.md``): ``PET`` and ``ET`` need
CommonRoad intersections, which Lanelet2 maps do not define (inf on every pair); ``THW`` and
``HW`` are finite for lane followers only (9% and 28% of pairs; ``TTC``, finite for 16%, is the
time-scale measure kept); ``ALongReq`` and ``DST`` are 0 for most pairs (median 0); ``TTCStar`` (the
recorded ego against every obstacle and a road boundary crime triangulates per window) was
finite on 3 of 60 windows. Cost of the kept three: about 0.15-0.26 s per window (median).
"""

from __future__ import annotations

import logging
import math
import warnings
from contextlib import contextmanager
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # cobev.scenarios.mining imports this module: no cycle at run time
    from cobev.data.recording import Recording
    from cobev.data.roadmap import RoadMap
    from cobev.scenarios.windows import Scenario

#: The columns added to ``criticality.csv`` (module docstring), in order.
CRIME_COLUMNS = ("crime_dce_m", "crime_ttce_s", "crime_dce_agent", "crime_ttc_s",
                 "crime_ttc_agent", "crime_note")
#: Agents farther than this from the ego at t = 0 (box centres) are not measured.
RADIUS_M = 40.0
#: The note of a row that is not computed because it is not critical.
NOT_CRITICAL = "not computed: not a critical window (n_collide_unseen = 0)"


@dataclass(frozen=True)
class Measures:
    """One window's crime measures (module docstring for each field).

    Attributes:
        dce_m, ttce_s, dce_agent: the closest encounter, its time and its agent.
        ttc_s, ttc_agent: the smallest finite TTC and its agent (``inf``, ``""`` when none).
        agents: how many agents were measured.
    """

    dce_m: float
    ttce_s: float
    dce_agent: str
    ttc_s: float
    ttc_agent: str
    agents: int

    def row(self) -> dict:
        """The ``criticality.csv`` columns (floats with 3 decimals, ``inf`` written as such)."""
        def num(x: float) -> str:
            return "inf" if math.isinf(x) else f"{x:.3f}"

        return {"crime_dce_m": num(self.dce_m), "crime_ttce_s": num(self.ttce_s),
                "crime_dce_agent": self.dce_agent, "crime_ttc_s": num(self.ttc_s),
                "crime_ttc_agent": self.ttc_agent, "crime_note": ""}


def empty_row(note: str) -> dict:
    """The crime columns of a row that has no measures, with the reason."""
    return {**{c: "" for c in CRIME_COLUMNS}, "crime_note": note}


@contextmanager
def _quiet():
    """Silence crime's logging (its libraries also log through the root logger, whose
    ``logging.warning`` would install a stderr handler on a root without one: a NullHandler
    stands in while crime runs) and the deprecation warnings of commonroad-io's protobuf code."""
    root = logging.getLogger()
    stand_in = logging.NullHandler()
    root.addHandler(stand_in)
    disabled = logging.root.manager.disable
    logging.disable(logging.CRITICAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            yield
        finally:
            logging.disable(disabled)
            root.removeHandler(stand_in)


@lru_cache(maxsize=1)
def crime_status() -> tuple[str, str]:
    """(version, "") when commonroad-crime imports, else ("", why not) -- never raises.

    commonroad-crime imports commonroad-io's protobuf reader, whose generated code needs
    protobuf 3.20.x (or ``PROTOCOL_BUFFERS_PYTHON_IMPLEMENTATION=python``); that failure, a
    missing package and any other import error become the reason.
    """
    from cobev.export.extras import INSTALL, missing_modules

    missing = missing_modules("crime")
    if missing:
        return "", (f"commonroad-crime not installed (missing {', '.join(missing)}); "
                    f"install: {INSTALL['crime']}")
    try:
        with _quiet():
            import commonroad_crime
            import commonroad_crime.measure  # noqa: F401 - the measures must import too
    except Exception as exc:  # noqa: BLE001 - any import failure is a reason, not a crash
        return "", f"commonroad-crime does not import: {type(exc).__name__}: {str(exc)[:200]}"
    from importlib.metadata import version

    return version("commonroad-crime") or getattr(commonroad_crime, "__version__", "?"), ""


def _scene(recording: Recording, roadmap: RoadMap, scenario: Scenario, radius_m: float):
    """(CommonRoad scenario of the planning window, ego obstacle id, {obstacle id: track id})."""
    import copy

    from commonroad.scenario.scenario import Scenario as CrScenario
    from commonroad.scenario.scenario import Tag

    from cobev.export.commonroad import DT_S, consecutive_runs, dynamic_obstacle, network_of

    frames = np.concatenate([[scenario.frame0], scenario.plan_frames])
    states, present = recording.window(frames)  # Shape: (A, 1 + T, 5), (A, 1 + T)
    network, ids = network_of(roadmap)
    cr = CrScenario(DT_S)
    cr.tags = {Tag.URBAN}
    cr.add_objects(copy.deepcopy(network))
    ego = scenario.ego
    ego_id = ids.next_free_id
    cr.add_objects(dynamic_obstacle(ego_id, str(recording.agent_types[ego]),
                                    recording.length[ego], recording.width[ego], 0, states[ego]))
    dist = np.linalg.norm(states[:, 0, :2] - states[ego, 0, :2], axis=1)
    tracks: dict[int, str] = {}
    next_id = ego_id + 1
    for a in np.flatnonzero(present[:, 0] & (dist <= radius_m)):
        if a == ego:
            continue
        first, last = consecutive_runs(present[a])[0]  # present at t = 0: the run from step 0
        cr.add_objects(dynamic_obstacle(next_id, str(recording.agent_types[a]),
                                        recording.length[a], recording.width[a], 0,
                                        states[a, first:last + 1]))
        tracks[next_id] = str(recording.track_ids[a])
        next_id += 1
    cr.assign_obstacles_to_lanelets()
    return cr, ego_id, tracks


@lru_cache(maxsize=1)
def _config_template():
    """A CriMe configuration, built once (its vehicle parameters take a while to load)."""
    from commonroad_crime.data_structure.configuration import CriMeConfiguration

    return CriMeConfiguration()


def window_measures(recording: Recording, roadmap: RoadMap, scenario: Scenario,
                    radius_m: float = RADIUS_M) -> Measures:
    """crime's DCE, TTCE and TTC of the ego's recorded planning window (module docstring).

    Raises:
        whatever commonroad-crime raises (its curvilinear frame needs the ego on a lanelet at
        t = 0); :func:`crime_columns` turns it into a note.
    """

    with _quiet():
        from commonroad_crime.measure import DCE, TTC, TTCE

        cr, ego_id, tracks = _scene(recording, roadmap, scenario, radius_m)
        cfg = _config_template()  # reused: update() replaces its scenario and ego
        cfg.update(ego_id=ego_id, sce=cr)
        best = (math.inf, math.inf, "")
        ttc = (math.inf, "")
        if tracks:
            dce, ttce, ttc_m = DCE(cfg), TTCE(cfg), TTC(cfg)
            for oid, track in tracks.items():
                d = float(dce.compute(oid, 0, verbose=False))
                if d <= best[0]:  # ties: the earlier encounter, then the smaller track id
                    best = min(best, (d, float(ttce.compute(oid, 0, verbose=False)), track))
                try:
                    t = float(ttc_m.compute(oid, 0, verbose=False))
                except Exception:  # noqa: BLE001 - crime's TTC raises off its projection domain
                    t = math.nan
                if math.isfinite(t) and t < ttc[0]:
                    ttc = (t, track)
    return Measures(best[0], best[1], best[2], ttc[0], ttc[1], len(tracks))


def crime_columns(recording: Recording, roadmap: RoadMap | None, scenario: Scenario,
                  critical: bool) -> dict:
    """The crime columns of one ``criticality.csv`` row; never raises.

    Computed for critical windows only (``critical``: some candidate hits an agent the ego never
    saw): crime takes 0.15-0.26 s per window (median, real locations), ten times what
    identifying a window costs, too slow for every window of a root.
    """
    version, why = crime_status()
    if not version:
        return empty_row(why)
    if not critical:
        return empty_row(NOT_CRITICAL)
    if roadmap is None:
        return empty_row("not computed: the scene has no map")
    try:
        return window_measures(recording, roadmap, scenario).row()
    except Exception as exc:  # noqa: BLE001 - a crime failure is a note on the row
        return empty_row(f"commonroad-crime failed: {type(exc).__name__}: {str(exc)[:160]}")
