"""One scenario window as CommonRoad XML (commonroad-io), with the ego's 64 candidates as
CommonRoad solutions (issue 22: "scenarios cannot leave the project").

What one window becomes (``<stem>`` = :func:`window_stem`):

- ``<stem>.xml``: a CommonRoad scenario and planning-problem set. Time step k is frame
  ``frame0 - (obs - 1) + k`` at dt = 0.1 s, so the whole window is there: the observation frames
  t = -29..0 are steps 0..29 and the planning frames t = 1..10 steps 30..39. The lanelet network
  of the scene's map (:mod:`cobev.export.lanelets`); every agent but the ego present at some
  frame of the window as a dynamic obstacle (its true box as a rectangle, its recorded states,
  one obstacle per run of consecutive frames; a twin's occluder and pedestrian included, with
  their types). The planning problem: the ego's recorded state at t = 0 (step 29) and a goal
  that follows its recorded path: its recorded box at t = +1 s grown by :data:`GOAL_MARGIN_M`
  (a rectangle, not goal lanelets, which commonroad-io would write as whole lanelets), to be
  reached at steps 30..39.
- ``<stem>.candidates/candidate_NN.xml``: candidate NN (``CandidateConfig.accelerations()``
  order) as a CommonRoad solution of that planning problem: a kinematic single-track (KS)
  trajectory of vehicle type BMW 320i (id 2) from step 29 (the initial state) to step 39,
  steering angle ``atan(wheelbase * yaw_rate / speed)``. The vehicle type is nominal (CommonRoad
  solutions name one of four); the ego's true box is in the sidecar.
- ``<stem>.cobev.json``: the sidecar: the window's identity (scene, recording, frame0, ego,
  supporters, kind, the twin's family, seed and ids), the time mapping, CommonRoad id ->
  track id of every obstacle and -> OSM id of every lanelet, the ego's box, and cobev's own
  collision label of every candidate (:func:`cobev.scenarios.identify.scenario_collisions`:
  which agents it overlaps, first step) for :mod:`cobev.export.agreement` to compare against.

Floats are written with every digit (``decimal_precision=17``), so the file reads back to the
same float64 values and the collision checker sees exactly the boxes cobev tested.

Benchmark ids (CommonRoad's ``ScenarioID``): country = the scene name's ISO 3166 alpha-3 token
(``ZAM`` when it has none, CommonRoad's code for made-up places), map name = the scene's other
tokens, map id = the v1.0 recording number + 1 (else a CRC of the name), configuration id =
frame0, prediction id = 10 * (ego's agent index + 1) + twin code (0 natural, 1 crossing,
2 parallel). The sidecar holds the exact identity.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
import zipfile
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from cobev.data.names import file_name, inside
from cobev.data.recording import Recording
from cobev.data.roadmap import RoadMap
from cobev.geometry import se2_matrix, transform_poses
from cobev.scenarios.candidates import CandidateConfig, make_candidates
from cobev.scenarios.windows import Scenario

#: Sidecar format name (bumped when its fields change).
SIDECAR_FORMAT = "cobev-commonroad-v1"
DT_S = 0.1
#: The goal region: the ego's recorded box at t = +1 s grown by this much, (along, across) metres.
GOAL_MARGIN_M = (2.0, 1.0)
#: The nominal CommonRoad vehicle of the candidate solutions (VehicleType id) and its wheelbase.
SOLUTION_VEHICLE_TYPE = 2  # BMW 320i
#: cobev agent type -> CommonRoad ObstacleType name (others: UNKNOWN).
OBSTACLE_TYPES = {"car": "CAR", "truck": "TRUCK", "van": "CAR", "bus": "BUS",
                  "bicycle": "BICYCLE", "motorcycle": "MOTORCYCLE", "pedestrian": "PEDESTRIAN",
                  "pedestrian/bicycle": "PEDESTRIAN"}
TWIN_CODES = {"": 0, "crossing": 1, "parallel": 2}
_CAND = CandidateConfig()


@dataclass(frozen=True, eq=False)
class Window:
    """One scenario window to export.

    Attributes:
        recording: the recording it is scored on (a twin's tracks included).
        roadmap: the scene's map.
        scenario: ego, supporters and frames (``cobev.scenarios.windows.make_scenario``).
        family: the twin's occluder family (``crossing``/``parallel``), ``""`` for a natural window.
        augmentation: the twin's ``cobev.scenarios.Augmentation`` (None when natural).
        seed: the base seed the supporters and the twin were drawn with.
    """

    recording: Recording
    roadmap: RoadMap
    scenario: Scenario
    family: str = ""
    augmentation: object = None
    seed: int = 0

    @property
    def kind(self) -> str:
        """``natural`` or ``twin-<family>`` (the kinds of Table 1, less the resolvable split)."""
        return f"twin-{self.family}" if self.family else "natural"


@dataclass(frozen=True, eq=False)
class Built:
    """A window as CommonRoad objects, before anything is written.

    Attributes:
        scenario: the ``commonroad.scenario.scenario.Scenario``.
        planning_problems: its ``PlanningProblemSet`` (one problem: the ego).
        solutions: (N,) ``commonroad.common.solution.Solution``, one per candidate.
        sidecar: the JSON-able record (module docstring).
        candidates_world: (N, T, 3) world poses (x, y, yaw) of the candidates at t = 1..T.
        collides: (N,) bool, cobev's label: the candidate overlaps some agent's true box.
    """

    scenario: object
    planning_problems: object
    solutions: list
    sidecar: dict
    candidates_world: np.ndarray
    collides: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))


def window_stem(window: Window) -> str:
    """The file stem of a window: its encoded identity joined by ``+`` (which
    :func:`cobev.data.names.file_name` never emits, so two windows never share a stem)."""
    sc = window.scenario
    parts = [file_name(sc.scene), file_name(window.recording.name.split("+aug")[0]),
             str(int(sc.frame0)), file_name(sc.ego_id)]
    return "+".join(parts + ([window.kind] if window.family else []))


def _scene_tokens(scene: str) -> tuple[str, str]:
    """(country alpha-3, alphanumeric map name) of a scene name such as DR_DEU_Roundabout_OF."""
    import iso3166

    tokens = [t for t in scene.replace("-", "_").split("_") if t]
    country = next((t for t in tokens if len(t) == 3 and t.upper() == t
                    and t in iso3166.countries_by_alpha3), None)
    rest = [t for t in tokens if t != country and t not in ("DR", "TC")] or ["Scene"]
    name = "".join(ch for ch in "".join(rest) if ch.isalnum()) or "Scene"
    return country or "ZAM", name


def scenario_id(window: Window):
    """The window's CommonRoad ``ScenarioID`` (module docstring)."""
    from commonroad.scenario.scenario import ScenarioID

    sc = window.scenario
    country, name = _scene_tokens(sc.scene)
    rec = window.recording.name.split("+aug")[0]
    map_id = int(rec) + 1 if rec.isdigit() and len(rec) < 9 else zlib.crc32(rec.encode()) % 999_999 + 1
    return ScenarioID(country_id=country, map_name=name, map_id=map_id,
                      configuration_id=int(sc.frame0), obstacle_behavior="T",
                      prediction_id=10 * (int(sc.ego) + 1) + TWIN_CODES.get(window.family, 3))


@lru_cache(maxsize=8)
def network_of(roadmap: RoadMap):
    """The roadmap's lanelet network and ids, built once per map. Every :class:`Built` scenario
    of the map holds this one network (writing it mutates nothing); copy it before assigning
    obstacles to lanelets or editing it (:mod:`cobev.export.crime` does)."""
    from cobev.export.lanelets import lanelet_network

    return lanelet_network(roadmap)


def consecutive_runs(present: np.ndarray) -> list[tuple[int, int]]:
    """[(first, last)] index ranges of the consecutive True runs of a (F,) bool array."""
    edges = np.diff(np.concatenate([[0], present.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True))


def _kinematics(state: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(speed, acceleration, yaw rate) of consecutive (F, 5) states (finite differences)."""
    speed = np.hypot(state[:, 3], state[:, 4])
    if len(state) < 2:
        return speed, np.zeros(1), np.zeros(1)
    return (speed, np.gradient(speed, DT_S), np.gradient(np.unwrap(state[:, 2]), DT_S))


def dynamic_obstacle(obstacle_id: int, kind: str, length: float, width: float, k0: int,
              state: np.ndarray):
    """A DynamicObstacle with a rectangle of the agent's box and its states from step k0."""
    from commonroad.geometry.shape import Rectangle
    from commonroad.prediction.prediction import TrajectoryPrediction
    from commonroad.scenario.obstacle import DynamicObstacle, ObstacleType
    from commonroad.scenario.state import CustomState, InitialState
    from commonroad.scenario.trajectory import Trajectory

    speed, acc, yaw_rate = _kinematics(state)
    values = [dict(position=state[i, :2].copy(), orientation=float(state[i, 2]),
                   velocity=float(speed[i]), acceleration=float(acc[i]),
                   yaw_rate=float(yaw_rate[i]), time_step=k0 + i) for i in range(len(state))]
    shape = Rectangle(float(length), float(width))
    prediction = None
    if len(values) > 1:
        traj = Trajectory(k0 + 1, [CustomState(**v) for v in values[1:]])
        prediction = TrajectoryPrediction(traj, shape)
    return DynamicObstacle(obstacle_id, getattr(ObstacleType, OBSTACLE_TYPES.get(kind, "UNKNOWN")),
                           shape, InitialState(**values[0], slip_angle=0.0), prediction)


def candidate_states(speed_mps: float, cfg: CandidateConfig = _CAND) -> tuple[np.ndarray, np.ndarray]:
    """(speed (N, T), yaw rate (N, T)) of the candidates at t = 1..T, the rollout's own rule
    (``cobev.scenarios.candidates.rollout``: v = max(v0 + a t, 0), yaw rate alpha t while moving)."""
    acc = cfg.accelerations()
    t = np.arange(1, cfg.steps + 1) * cfg.dt_s  # Shape: (T,)
    v = np.maximum(max(float(speed_mps), 0.0) + acc[:, 0:1] * t, 0.0)  # Shape: (N, T)
    return v, np.where(v > 0, acc[:, 1:2] * t, 0.0)


@lru_cache(maxsize=1)
def _wheelbase() -> float:
    """Wheelbase of the nominal solution vehicle (commonroad-vehicle-models), metres."""
    from vehiclemodels.parameters_vehicle2 import parameters_vehicle2

    p = parameters_vehicle2()
    return float(p.a + p.b)


def _solutions(window: Window, sid, pp_id: int, k0: int, ego_state: np.ndarray,
               local: np.ndarray, cfg: CandidateConfig) -> tuple[list, np.ndarray]:
    """One KS Solution per candidate and the (N, T, 3) world poses."""
    from commonroad.common.solution import (
        CostFunction,
        PlanningProblemSolution,
        Solution,
        VehicleModel,
        VehicleType,
    )
    from commonroad.scenario.state import KSState
    from commonroad.scenario.trajectory import Trajectory
    wheelbase = _wheelbase()
    speed0 = float(np.hypot(ego_state[3], ego_state[4]))
    world = transform_poses(se2_matrix(*ego_state[:3]), local)  # Shape: (N, T, 3)
    yaw = float(ego_state[2]) + local[..., 2]  # continuous, unlike the wrapped world yaw
    v, omega = candidate_states(speed0, cfg)
    steer = np.where(v > 0, np.arctan(wheelbase * omega / np.maximum(v, 1e-9)), 0.0)
    out = []
    for n in range(len(local)):
        states = [KSState(time_step=k0, position=ego_state[:2].copy(), steering_angle=0.0,
                          velocity=speed0, orientation=float(ego_state[2]))]
        states += [KSState(time_step=k0 + 1 + t, position=world[n, t, :2].copy(),
                           steering_angle=float(steer[n, t]), velocity=float(v[n, t]),
                           orientation=float(yaw[n, t])) for t in range(local.shape[1])]
        pps = PlanningProblemSolution(pp_id, VehicleModel.KS, VehicleType(SOLUTION_VEHICLE_TYPE),
                                      CostFunction.JB1, Trajectory(k0, states))
        out.append(Solution(sid, [pps], date=None, computation_time=None, processor_name=None))
    return out, world


def build(window: Window, cand_cfg: CandidateConfig = _CAND) -> Built:
    """The window as CommonRoad objects and its sidecar (module docstring).

    Raises:
        ValueError: the candidate steps do not match the planning frames, or the ego is absent
            at frame0.
    """
    from commonroad.common.util import Interval
    from commonroad.geometry.shape import Rectangle
    from commonroad.planning.goal import GoalRegion
    from commonroad.planning.planning_problem import PlanningProblem, PlanningProblemSet
    from commonroad.scenario.scenario import Scenario as CrScenario
    from commonroad.scenario.state import CustomState, InitialState

    from cobev.scenarios.identify import scenario_collisions

    rec, sc = window.recording, window.scenario
    if cand_cfg.steps != len(sc.plan_frames):
        raise ValueError(f"CandidateConfig.steps = {cand_cfg.steps} but the window plans "
                         f"{len(sc.plan_frames)} frames")
    frames = sc.frames
    first, k0 = int(frames[0]), len(sc.obs_frames) - 1
    sid = scenario_id(window)
    network, lanelet_ids = network_of(window.roadmap)
    cr = CrScenario(DT_S, scenario_id=sid, author="cobev", affiliation="",
                    source=f"cobev export of {rec.scene}/{rec.name}")
    cr.add_objects(network)  # shared with every window of the map (see network_of)
    states, present = rec.window(frames)  # Shape: (A, F, 5), (A, F)
    next_id = lanelet_ids.next_free_id
    obstacles: dict[str, dict] = {}
    for a in range(rec.num_agents):
        if a == sc.ego:
            continue
        for s, e in consecutive_runs(present[a]):
            obs = dynamic_obstacle(next_id, str(rec.agent_types[a]), rec.length[a], rec.width[a],
                            int(s), states[a, s:e + 1])
            cr.add_objects(obs)
            obstacles[str(next_id)] = {"track_id": str(rec.track_ids[a]),
                                       "type": str(rec.agent_types[a]),
                                       "first_step": int(s), "last_step": int(e)}
            next_id += 1
    ego_track = states[sc.ego]
    ego0 = ego_track[k0]
    speed, acc, yaw_rate = _kinematics(ego_track[k0 - 1:k0 + 1] if k0 > 0 else ego_track[:1])
    initial = InitialState(time_step=k0, position=ego0[:2].copy(), orientation=float(ego0[2]),
                           velocity=float(speed[-1]), acceleration=float(acc[-1]),
                           yaw_rate=float(yaw_rate[-1]), slip_angle=0.0)
    end = ego_track[-1]
    length, width = float(rec.length[sc.ego]), float(rec.width[sc.ego])
    goal_shape = Rectangle(length + 2 * GOAL_MARGIN_M[0], width + 2 * GOAL_MARGIN_M[1],
                           center=end[:2].copy(), orientation=float(end[2]))
    # A shape, not goal lanelets: commonroad-io writes a goal with lanelets as those lanelets
    # alone, which would widen it to whole lanelets.
    goal = GoalRegion([CustomState(time_step=Interval(k0 + 1, len(frames) - 1),
                                   position=goal_shape)])
    pp_id = next_id
    pps = PlanningProblemSet([PlanningProblem(pp_id, initial, goal)])
    local = make_candidates(float(np.hypot(ego0[3], ego0[4])), cand_cfg)
    solutions, world = _solutions(window, sid, pp_id, k0, ego0, local, cand_cfg)
    col = scenario_collisions(rec, sc, cand_cfg)
    hit_t = col.hits.any(axis=2)  # Shape: (N, T): candidate n overlaps someone at step t
    ids = rec.track_ids
    aug = window.augmentation
    sidecar = {
        "format": SIDECAR_FORMAT,
        "benchmark_id": str(sid),
        "scene": sc.scene, "recording": rec.name.split("+aug")[0], "frame0": int(sc.frame0),
        "ego_id": sc.ego_id, "supporters": list(sc.comm_ids), "kind": window.kind,
        "seed": int(window.seed),
        "twin": None if aug is None else {
            "family": window.family, "occluder_id": aug.occluder_id,
            "pedestrian_id": aug.pedestrian_id, "seed": aug.seed,
            "parameters": aug.parameters},
        "dt_s": DT_S, "first_frame": first, "time_step_of_frame0": k0,
        "ego": {"length_m": length, "width_m": width, "planning_problem_id": pp_id,
                "type": str(rec.agent_types[sc.ego])},
        "obstacles": obstacles,
        "lanelets": {str(k): v for k, v in lanelet_ids.osm_of.items()},
        "candidates": {
            "files": [candidate_name(window, n) for n in range(len(local))],
            "accelerations": cand_cfg.accelerations().tolist(),
            "solution_vehicle_type": SOLUTION_VEHICLE_TYPE,
            "collides": col.candidate_collides.tolist(),
            "colliders": [sorted(str(ids[a]) for a in col.agents[col.collides[n]])
                          for n in range(len(local))],
            "first_step": [int(x) for x in np.where(hit_t.any(axis=1),
                                                     hit_t.argmax(axis=1) + 1, -1)],
        },
    }
    return Built(cr, pps, solutions, sidecar, world, col.candidate_collides.copy())


def candidate_name(window: Window, n: int) -> str:
    """The relative file name of candidate ``n``'s solution."""
    return f"{window_stem(window)}.candidates/candidate_{n:02d}.xml"


def _tags(scene: str):
    from commonroad.scenario.scenario import Tag

    tags = {Tag.URBAN}
    low = scene.lower()
    for word, tag in (("roundabout", Tag.ROUNDABOUT), ("intersection", Tag.INTERSECTION),
                      ("merg", Tag.MERGING_LANES)):
        if word in low:
            tags.add(tag)
    return tags


def write_built(built: Built, window: Window, folder: Path) -> list[str]:
    """Write a built window's files into ``folder`` (a staging folder: plain writes); returns
    their names relative to it."""
    from commonroad.common.solution import CommonRoadSolutionWriter
    from commonroad.common.writer.file_writer_interface import OverwriteExistingFile, precision
    from commonroad.common.writer.file_writer_xml import XMLFileWriter
    from commonroad.scenario.scenario import Location

    stem = window_stem(window)
    folder = Path(folder)
    scen_path = inside(folder, f"{stem}.xml")
    decimals = precision.decimals  # commonroad-io keeps the precision in a global: restored
    try:
        XMLFileWriter(built.scenario, built.planning_problems, author="cobev", affiliation="",
                      source=built.scenario.source, tags=_tags(window.scenario.scene),
                      location=Location(), decimal_precision=17).write_to_file(
            str(scen_path), OverwriteExistingFile.ALWAYS)
    finally:
        precision.decimals = decimals
    names = [scen_path.name]
    cand_dir = inside(folder, f"{stem}.candidates")
    cand_dir.mkdir(exist_ok=True)
    for name, sol in zip(built.sidecar["candidates"]["files"], built.solutions, strict=True):
        path = inside(folder, name)
        CommonRoadSolutionWriter(sol).write_to_file(str(path.parent), path.name, overwrite=True)
        names.append(name)
    side = inside(folder, f"{stem}.cobev.json")
    side.write_text(json.dumps(built.sidecar, indent=1))
    names.append(side.name)
    return names


def read_back(path: str | Path):
    """(scenario, planning problem set) of an exported ``<stem>.xml``, read by commonroad-io.

    Raises:
        ValueError: commonroad-io cannot read it (naming the file).
    """
    from commonroad.common.reader.file_reader_xml import XMLFileReader

    try:
        return XMLFileReader(str(path)).open()
    except Exception as exc:  # noqa: BLE001 - commonroad-io raises many kinds
        raise ValueError(f"{path}: commonroad-io cannot read it back: {exc}") from exc


def read_solution(path: str | Path):
    """The ``commonroad.common.solution.Solution`` of an exported candidate file."""
    from commonroad.common.solution import CommonRoadSolutionReader

    try:
        return CommonRoadSolutionReader.open(str(path))
    except Exception as exc:  # noqa: BLE001 - commonroad-io raises many kinds
        raise ValueError(f"{path}: commonroad-io cannot read the solution: {exc}") from exc


def export_window(
    recording: Recording,
    roadmap: RoadMap,
    scenario: Scenario,
    out_dir: str | Path,
    *,
    family: str = "",
    augmentation=None,
    seed: int = 0,
    overwrite: bool = False,
    cand_cfg: CandidateConfig = _CAND,
) -> list[Path]:
    """Export one window (e.g. the dashboard's current one) into ``out_dir``; returns the paths.

    ``recording`` is the one the window is scored on (with a twin's or a hand-made
    augmentation's tracks applied); ``family`` and ``augmentation`` name the twin for the
    sidecar. The files are written into a staging folder inside ``out_dir`` and renamed into
    place once all are complete; an existing file of the same window is refused unless
    ``overwrite``.

    Raises:
        MissingExtra: the ``[commonroad]`` extra is not installed.
        FileExistsError: the window's files exist and ``overwrite`` is False.
    """
    from cobev.export.extras import require

    require("commonroad", "exporting a CommonRoad scenario")
    window = Window(recording, roadmap, scenario, family, augmentation, seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = window_stem(window)
    targets = [inside(out, f"{stem}{s}") for s in (".xml", ".candidates", ".cobev.json")]
    if not overwrite and any(os.path.lexists(t) for t in targets):
        raise FileExistsError(f"{targets[0]} (or its candidates) exists; pass overwrite=True")
    stage = Path(tempfile.mkdtemp(dir=out, prefix=".cobev-stage-"))
    try:
        names = write_built(build(window, cand_cfg), window, stage)
        cand = inside(out, f"{stem}.candidates")
        if cand.is_dir() and not cand.is_symlink():
            shutil.rmtree(cand)
        os.replace(stage / f"{stem}.candidates", cand)
        for name in names:
            if "/" not in name:
                os.replace(stage / name, inside(out, name))
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return [inside(out, n) for n in names]


def export_window_zip(
    recording: Recording,
    roadmap: RoadMap,
    scenario: Scenario,
    *,
    family: str = "",
    augmentation=None,
    seed: int = 0,
    cand_cfg: CandidateConfig = _CAND,
) -> tuple[str, bytes]:
    """(file name, bytes) of a zip holding one window's export (for a browser download)."""
    from cobev.export.extras import require

    require("commonroad", "exporting a CommonRoad scenario")
    window = Window(recording, roadmap, scenario, family, augmentation, seed)
    with tempfile.TemporaryDirectory() as tmp:
        names = write_built(build(window, cand_cfg), window, Path(tmp))
        buf = tempfile.SpooledTemporaryFile()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            for name in sorted(names):
                zf.write(Path(tmp) / name, name)
        buf.seek(0)
        return f"{window_stem(window)}.commonroad.zip", buf.read()


def timed_build_and_write(window: Window, folder: Path,
                          cand_cfg: CandidateConfig = _CAND) -> tuple[list[str], float, Built]:
    """(file names, seconds, built) of building and writing one window into ``folder``."""
    t0 = time.perf_counter()
    built = build(window, cand_cfg)
    names = write_built(built, window, folder)
    return names, time.perf_counter() - t0, built
