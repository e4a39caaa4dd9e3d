"""Per-client session state: which scenario, what the user changed, and the cached results.

The editable part is a frozen :class:`EditState`; every action returns a new one and pushes the
old one on the undo stack. The time step is not part of it (scrubbing is not undone). Results
come from ``cobev.pipeline.run_scenario`` (the same function the CLI uses) through a per-session
``StageCache``: a mode switch re-runs only fusion, a communicator toggle only scores the new
supporter, an occluder drag re-forecasts (the recording changed), a time scrub recomputes only
that frame's scans and rasters, cached per frame.

What the science says comes from ``cobev``, never re-derived here: collisions and the agents
the ego never saw from the pipeline's result (``ScenarioResult.collisions`` / ``unseen``; a
frame, drawn before the pipeline runs, asks the same cached stage, ``cobev.pipeline.ego_unseen``),
and the vehicles that may be switched on as supporters from the window rule
(``cobev.scenarios.windows.supporter_pool``, the pool ``make_scenario`` draws from). The
placement edits are a component, :class:`cobev_app.model.edits.Placements`.
"""

from __future__ import annotations

import dataclasses
import functools
import threading
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from cobev.data import Recording, RoadMap
from cobev.pipeline import (
    MODES,
    PipelineSettings,
    ScenarioResult,
    StageCache,
    ego_unseen,
    run_scenario,
    scene_observation,
)
from cobev.scenarios.augment import Augmentation, apply_augmentation
from cobev.scenarios.windows import Scenario, make_scenario, supporter_pool
from cobev_app.model.catalog import Catalog, ScenarioEntry
from cobev_app.model.edits import Placements
from cobev_app.model.state import MAX_COMM_CHOICES, T_MAX, T_MIN, EditState, FrameView, Placed

#: Edited recordings a session keeps (least recently used dropped; one per placed prefix).
RECORDINGS_KEPT = 24


class Session:
    """One client's state and the calls into ``cobev`` (thread-safe: one lock per session).

    Attributes:
        catalog, base_settings: what it was made with.
        cache: the stage cache every pipeline call of the session shares.
        entry: the scenario open (None before the first :meth:`load`); with it, ``base`` (its
            recording without placed agents), ``roadmap``, ``scenario0`` (the scenario as
            opened: its seeded supporters), ``comm_choices`` (the vehicles that may be
            switched on as supporters) and ``placements`` (the placement edits).
        state: the current edit state; ``undo_stack`` / ``redo_stack`` the others.
        t: the time offset shown (not part of the edit state: scrubbing is not undone).
    """

    def __init__(self, catalog: Catalog, settings: PipelineSettings | None = None) -> None:
        self.catalog = catalog
        self.base_settings = settings or PipelineSettings()
        self.cache = StageCache()
        self.lock = threading.RLock()
        self.entry: ScenarioEntry | None = None
        self.base: Recording | None = None
        self.roadmap: RoadMap | None = None
        self.scenario0: Scenario | None = None
        self.comm_choices: tuple[int, ...] = ()
        self.placements: Placements | None = None
        self.state = EditState(comm=())
        self.undo_stack: list[EditState] = []
        self.redo_stack: list[EditState] = []
        self.t = 0
        self._recordings: OrderedDict[tuple, Recording] = OrderedDict()
        self._last_tag: str | None = None

    # ------------------------------------------------------------------ loading
    def load(self, entry: ScenarioEntry) -> None:
        """Open a scenario of the index (clears edits and the undo stack).

        An augmented twin of a mined index is regenerated (``Catalog.twin``) and its occluder
        and pedestrian become placed agents: the user can drag them like their own; so do the
        agents an exported root added (``Catalog.opened``). The scenario an exported root pins
        opens with its supporters, mode, rule, strategy and time (``Catalog.pinned``).
        """
        with self.lock:
            try:  # everything the scenario needs, before the session changes (all or nothing)
                rec, placed = self.catalog.opened(entry)
                roadmap = self.catalog.map(entry.source, entry.scene)
                ego = rec.index_of(entry.ego_id)
                scenario0 = make_scenario(
                    rec, entry.frame0, ego, self.catalog.window, self.catalog.seed
                )
                pin = self.catalog.pinned(entry)
                if pin is not None:
                    comm = tuple(sorted(rec.index_of(c) for c in pin.comm_ids))
            except (KeyError, ValueError) as exc:  # a row that names what is not there
                reason = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
                self.catalog.drop(entry, str(reason))
                raise ValueError(f"scenario {entry.scene}/{entry.recording} frame0 "
                                 f"{entry.frame0} ego {entry.ego_id} does not open: "
                                 f"{reason}") from None
            self.base = rec
            self.roadmap = roadmap
            self.scenario0 = scenario0
            self.entry = entry
            self.comm_choices = self._comm_choices()
            self.placements = Placements(rec, roadmap, scenario0, self.catalog.window,
                                         self.base_settings.sim)
            self.state = EditState(comm=tuple(self.scenario0.comm), placed=placed)
            self.t = 0
            if pin is not None:  # an exported scenario: as the user left it
                self.state = EditState(comm, pin.mode, pin.selection, pin.extraction, placed)
                self.set_time(pin.t)
            self.undo_stack.clear()
            self.redo_stack.clear()
            self.cache.clear()
            self._recordings.clear()

    def color_slot(self, agent: int) -> int:
        """The colour of a sensor, fixed for the scenario: 0 for the ego, else 1 + its place
        among the communicators it could switch on (``comm_choices``), so a supporter keeps its
        colour when another is switched off."""
        if agent == self.scenario0.ego:
            return 0
        try:
            return 1 + self.comm_choices.index(int(agent))
        except ValueError:
            return 1 + len(self.comm_choices)

    def _comm_choices(self) -> tuple[int, ...]:
        """The vehicles that may be switched on as supporters: the window rule's pool
        (``supporter_pool``: present over the whole window, within the communication range),
        the scenario's own supporters first, then by distance to the ego; at most
        ``MAX_COMM_CHOICES``."""
        sc, rec = self.scenario0, self.base
        pool = supporter_pool(rec, int(sc.frame0), sc.ego, self.catalog.window)
        ego_xy = rec.state_at(sc.ego, sc.frame0)[:2]
        dist = np.array([np.linalg.norm(rec.state_at(int(a), sc.frame0)[:2] - ego_xy)
                         for a in pool])
        near = [int(a) for a in pool[np.argsort(dist, kind="stable")]]
        ordered = list(sc.comm) + [a for a in near if a not in sc.comm]
        return tuple(ordered[:MAX_COMM_CHOICES])

    # ------------------------------------------------------------------ derived
    @property
    def recording(self) -> Recording:
        """The base recording with the placed agents added: one object per placement (the
        same object again for an equal one: undo, redo, a drag back over a spot it left), so
        every stage cached by recording (frame views, results, collisions) is reused."""
        placed = self.state.placed
        sc = self.scenario0
        # Keyed by what the augmentation reads, per prefix of the placed agents (they are
        # applied in order): moving the last one (the user's occluder, after a twin's
        # occluder and pedestrian) re-applies only that one.
        keys, key = [], (sc.ego_id, int(sc.frame0))
        for p in placed:
            key = (*key, (p.kind, p.track_id, tuple(p.size), p.frames.tobytes(),
                          p.poses.tobytes()))
            keys.append(key)
        rec, done = self.base, 0
        for k in range(len(placed), 0, -1):
            hit = self._recordings.get(keys[k - 1])
            if hit is not None:
                self._recordings.move_to_end(keys[k - 1])
                rec, done = hit, k
                break
        for k in range(done, len(placed)):
            rec = apply_augmentation(rec, placed[k].augmentation(sc.ego_id, sc.frame0))
            self._recordings[keys[k]] = rec
            while len(self._recordings) > RECORDINGS_KEPT:
                self._recordings.popitem(last=False)
        return rec

    @property
    def scenario(self) -> Scenario:
        comm = tuple(sorted(self.state.comm))
        ids = tuple(str(self.base.track_ids[a]) for a in comm)
        return dataclasses.replace(self.scenario0, comm=comm, comm_ids=ids)

    @property
    def settings(self) -> PipelineSettings:
        s = self.state
        return replace(
            self.base_settings, mode=s.mode, selection=s.selection, extraction=s.extraction
        )

    def result(self, all_modes: bool = True, mode: str | None = None) -> ScenarioResult:
        """The pipeline's result for the current state (stages memoised in ``self.cache``).

        ``all_modes=False`` computes only the chosen mode (what the scene shows); the results
        panel then asks for every mode, reusing the cached forecasts and scores. ``mode``:
        another mode's decision on the same state (the story banner names each mode's plan).
        """
        with self.lock:
            return self.result_job(all_modes, mode)()

    def result_job(self, all_modes: bool = True, mode: str | None = None
                   ) -> Callable[[], ScenarioResult]:
        """:meth:`result` of the current state as a call that needs no lock: it reads only
        values fixed now (the recording, scenario and settings of this state) and the
        thread-safe stage cache, so the dashboard's plan worker runs it off the client's lock
        while the next edit is drawn. Its value is cached under the key :meth:`result` asks
        for on this state, so ``result()`` then returns that very object."""
        with self.lock:
            rec, sc, roadmap, cache = self.recording, self.scenario, self.roadmap, self.cache
            st = replace(self.settings, all_modes=all_modes)
            if mode is not None:
                st = replace(st, mode=mode)
            key = ("result", rec, sc.comm, st)
        return functools.partial(cache.get, key,
                                 functools.partial(run_scenario, rec, roadmap, sc, st, cache))

    def frame_view(self, t: int | None = None) -> FrameView:
        """Boxes, roles, scans and rasters at time offset ``t`` (default: the current one)."""
        with self.lock:
            t = self.t if t is None else int(t)
            rec, sc = self.recording, self.scenario
            key = ("frame", rec, sc.comm, t)
            return self.cache.get(key, lambda: self._frame_view(rec, sc, t))

    def _frame_view(self, rec: Recording, sc: Scenario, t: int) -> FrameView:
        frame = int(sc.frame0 + t)
        boxes = rec.boxes_at(frame)
        added = set(range(self.base.num_agents, rec.num_agents))
        comm_on, choices = set(sc.comm), set(self.comm_choices)
        roles = tuple(
            "ego"
            if a == sc.ego
            else "comm"
            if a in comm_on
            else "idle"
            if a in choices
            else "added"
            if a in added
            else "pedestrian"
            if rec.is_pedestrian[a]
            else "other"
            for a in boxes.agent_index.tolist()
        )
        # The pipeline's "never seen" stage: the value the result holds (``unseen``), asked for
        # here because an edit's first window is drawn before the pipeline runs.
        unseen = ego_unseen(rec, sc, self.base_settings.sim.lidar, self.cache)
        sensors = (sc.ego, *sc.comm)
        scans, obs = [], []
        present = set(boxes.agent_index.tolist())
        for a in sensors:
            if a in present:
                scan, ob = scene_observation(
                    rec, a, frame, self.base_settings.sim, cache=self.cache
                )
            else:
                scan, ob = None, None
            scans.append(scan)
            obs.append(ob)
        return FrameView(
            t,
            frame,
            boxes.agent_index,
            boxes.xy,
            boxes.yaw,
            boxes.length,
            boxes.width,
            roles,
            unseen[boxes.agent_index],
            sensors,
            tuple(scans),
            tuple(obs),
        )

    # ------------------------------------------------------------------ actions
    def _push(self, new: EditState, tag: str | None = None) -> EditState:
        """Make ``new`` current; consecutive actions with the same ``tag`` (one drag) share one
        undo entry."""
        with self.lock:
            if new != self.state:
                if tag is None or tag != self._last_tag:
                    self.undo_stack.append(self.state)
                    del self.undo_stack[:-100]
                self.redo_stack.clear()
                self.state = new
            self._last_tag = tag
            return self.state

    def begin_edit(self) -> None:
        """Start a new gesture: the next tagged action gets its own undo entry."""
        self._last_tag = None

    def undo(self) -> bool:
        """Restore the previous edit state; False when there is nothing to undo."""
        with self.lock:
            if not self.undo_stack:
                return False
            self.redo_stack.append(self.state)
            self.state = self.undo_stack.pop()
            self._last_tag = None
            return True

    def redo(self) -> bool:
        """Re-apply the last undone edit state; False when there is nothing to redo."""
        with self.lock:
            if not self.redo_stack:
                return False
            self.undo_stack.append(self.state)
            self.state = self.redo_stack.pop()
            self._last_tag = None
            return True

    def restore(self, state: EditState, t: int) -> None:
        """Make ``state`` current at time offset ``t`` (a shared link), as one undoable edit."""
        self._push(state)
        self.set_time(t)

    def set_time(self, t: int) -> int:
        self.t = int(np.clip(int(t), T_MIN, T_MAX))
        return self.t

    def set_comm(self, agent: int, on: bool) -> EditState:
        if agent not in self.comm_choices:
            raise ValueError(f"agent {agent} cannot communicate in this scenario")
        comm = set(self.state.comm)
        (comm.add if on else comm.discard)(int(agent))
        return self._push(replace(self.state, comm=tuple(sorted(comm))))

    def set_num_comm(self, n: int) -> EditState:
        """Switch on the first ``n`` communication-capable vehicles (the rest off)."""
        n = int(np.clip(n, 0, len(self.comm_choices)))
        return self._push(replace(self.state, comm=tuple(sorted(self.comm_choices[:n]))))

    def set_mode(self, mode: str) -> EditState:
        if mode not in MODES:
            raise ValueError(f"unknown mode {mode!r}; modes: {', '.join(MODES)}")
        return self._push(replace(self.state, mode=mode))

    def set_selection(self, rule: str) -> EditState:
        from cobev.planning import SELECTION_RULES

        SELECTION_RULES.get_named(rule)
        return self._push(replace(self.state, selection=rule))

    def set_extraction(self, strategy: str) -> EditState:
        from cobev.planning import EXTRACTION_STRATEGIES

        EXTRACTION_STRATEGIES.get_named(strategy)
        return self._push(replace(self.state, extraction=strategy))

    # ------------------------------------------------------------------ placements
    def add_occluder(self, pose: np.ndarray | None = None, size=(10.0, 2.5)) -> Placed:
        """A parked truck over the whole window (``Placements.add_occluder``)."""
        with self.lock:
            new, p = self.placements.add_occluder(self.state, self.recording, pose, size)
            self._push(new)
            return p

    def add_pedestrian(self, pose: np.ndarray | None = None, speed_mps: float = 1.4) -> Placed:
        """A pedestrian crossing the ego's path (``Placements.add_pedestrian``)."""
        with self.lock:
            new, p = self.placements.add_pedestrian(self.state, self.recording, pose, speed_mps)
            self._push(new)
            return p

    def move_placed(
        self, index: int, x: float, y: float, yaw: float, gesture: bool = False
    ) -> Placed:
        """Move a placed agent so that its pose at frame0 is (x, y, yaw), world frame.

        ``gesture``: part of one drag; the moves of a drag share one undo entry.
        """
        with self.lock:
            new, p = self.placements.move(self.state, index, x, y, yaw)
            self._push(new, tag=f"move:{p.track_id}" if gesture else None)
            return p

    def remove_placed(self, index: int) -> EditState:
        with self.lock:
            return self._push(self.placements.remove(self.state, index))

    def generate_adversarial(self, seed: int = 0) -> Augmentation:
        """An adversarial occluder + pedestrian on the session's recording, with the session's
        communicators as the supporters that must see the pedestrian
        (``Placements.adversarial``)."""
        with self.lock:
            new, aug = self.placements.adversarial(self.state, self.recording, self.scenario,
                                                   seed)
            self._push(new)
            return aug

    def augmentations(self) -> list[Augmentation]:
        """The placed agents as augmentations of the base recording (for export)."""
        return self.placements.augmentations(self.state)
