"""What one scenario's decisions are worth: the compact per-scenario record Table 1 aggregates.

``cobev.evaluation.run.run_job`` turns every ``ScenarioResult`` into a :class:`ScenarioRecord`
right after ``evaluate_scenario`` (a few hundred numbers; what crosses the process pool and
Ray), and ``cobev.evaluation.table1.aggregate`` averages records into rows.

Per method (:class:`MethodRecord`):

- **top-k share** (k = 1, 10): the share of the k best-ranked candidates that collide
  (DESIGN section 4). Under the tie rule ``"expected"`` (the default) a group of equal fused
  scores counts fractionally: with ``b`` candidates strictly better and ``g`` in the group, the
  group holds ``r = clip(k - b, 0, g)`` of the k slots, each member with probability ``r / g``
  (:func:`topk_weights`), so the share is the exact expectation over every order of the tied
  candidates. Methods without scores (``randTraj``: ``Decision.scores`` is None) and the named
  rules ``"seeded"`` / ``"brake-first"`` are scored on their ranking as it is (randTraj's uniform
  random permutation is already an unbiased draw of that expectation). A ranking that does not
  follow its own scores (not non-increasing) is also scored as it is.
- **progress_m**: path length of the chosen (top-1) plan over the planning second, metres
  (the expectation over the tied top group under ``"expected"``); the scenario keeps the ego's
  recorded path length over the same frames (``ego_progress_m``).
- **hard_brake**: the chosen plan brakes harder than 3 m/s^2 at some planning step (a candidate
  is a constant linear acceleration with the speed clamped at zero: the step deceleration
  ``(v(t) - v(t + dt)) / dt`` from ``v(t) = max(0, v0 + a t)``; an ego already stopped does not
  brake, whatever its command).
- **hits**: the chosen plan's collision by what it hits, ``ATTRIBUTION`` order: an agent the ego
  never saw at an observation frame / one it saw; a pedestrian (or bicycle) / a vehicle / the
  twin's added occluder. The agent hit is the one overlapped first (earliest planning step;
  several at that step share equally); each split sums to the plan's top-1 collision.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

#: A chosen plan brakes hard when some planning step decelerates more than this (m/s^2).
HARD_BRAKE_MPS2 = -3.0
#: What a top-1 collision hit, in the order of ``MethodRecord.hits``.
ATTRIBUTION = ("unseen", "seen", "pedestrian", "vehicle", "occluder")
TOP_K = (1, 10)


class MethodRecord(NamedTuple):
    """One method's outcome in one scenario (rates as shares in [0, 1]).

    Attributes:
        top1, top10: top-k collision share (module docstring).
        links: supporters used.
        bytes: bytes on the channel.
        progress_m: path length of the chosen plan, metres (NaN when unknown).
        hard_brake: probability the chosen plan brakes hard (NaN when unknown).
        hits: (5,) expected top-1 collision by what was hit, ``ATTRIBUTION`` order (NaN when
            unknown); ``hits[0] + hits[1] == hits[2] + hits[3] + hits[4] == top1``.
    """

    top1: float
    top10: float
    links: int
    bytes: int
    progress_m: float
    hard_brake: float
    hits: tuple[float, ...]


@dataclass(frozen=True, eq=False)
class ScenarioRecord:
    """One scenario as Table 1 needs it.

    Attributes:
        key: (scene, recording, frame0, ego_id).
        kind: Table 1 kind (``CriticalScenario.table_kind``: ``natural``,
            ``natural-resolvable``, ``twin-crossing``, ``twin-parallel``; ``all`` when unknown).
        twin: an augmented twin (``CriticalScenario.kind == "augmented"``).
        n_collide_unseen: candidates hitting an agent the ego never saw.
        comm_ids: the available supporters' track ids.
        n_candidates: N.
        n_colliding: candidates that collide.
        ego_progress_m: the ego's recorded path length over the planning frames (NaN unknown).
        methods: (method, n_com) -> MethodRecord.
    """

    key: tuple
    kind: str
    twin: bool
    n_collide_unseen: int
    comm_ids: tuple[str, ...]
    n_candidates: int
    n_colliding: int
    ego_progress_m: float = float("nan")
    methods: Mapping[tuple[str, int], MethodRecord] = field(default_factory=dict)

    @property
    def unavoidable(self) -> bool:
        """Every candidate collides: counted, never scored (DESIGN section 4)."""
        return self.n_colliding >= self.n_candidates > 0


def topk_weights(scores: np.ndarray | None, ranking: np.ndarray, k: int,
                 tie_rule: str = "expected") -> np.ndarray:
    """(N,) probability that each candidate is among the k best ranked.

    ``"expected"`` with scores: tied groups share their slots fractionally (module docstring).
    Otherwise (no scores, another rule, or a ranking that does not follow its scores): 1 for
    ``ranking[:k]``, 0 elsewhere.
    """
    ranking = np.asarray(ranking)
    n = len(ranking)
    k = min(int(k), n)
    w = np.zeros(n, dtype=np.float64)
    if tie_rule == "expected" and scores is not None:
        s = np.asarray(scores, dtype=np.float64)
        if s.shape == (n,) and not np.isnan(s).any() and np.all(np.diff(s[ranking]) <= 0):
            values, inverse, counts = np.unique(-s, return_inverse=True, return_counts=True)
            better = np.cumsum(counts) - counts  # candidates strictly better than each group
            slots = np.clip(k - better, 0, counts)
            return (slots / counts)[inverse.ravel()]
    w[ranking[:k]] = 1.0
    return w


def topk_share(colliding: np.ndarray, scores: np.ndarray | None, ranking: np.ndarray, k: int,
               tie_rule: str = "expected") -> float:
    """Share of the k best-ranked candidates that collide (its expectation over tie orders
    under ``"expected"``)."""
    w = topk_weights(scores, ranking, k, tie_rule)
    return float(w @ np.asarray(colliding, dtype=np.float64) / max(1.0, w.sum()))


def path_length(start_xy: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """(...,) length of the polyline start -> poses[..., 0, :2] -> ... (metres)."""
    p = np.asarray(poses, dtype=np.float64)[..., :2]
    start = np.broadcast_to(np.asarray(start_xy, np.float64), p[..., :1, :].shape)
    pts = np.concatenate([start, p], axis=-2)
    return np.linalg.norm(np.diff(pts, axis=-2), axis=-1).sum(axis=-1)


def hard_brakes(speed_mps: float, linear_accel: np.ndarray, dt_s: float, steps: int) -> np.ndarray:
    """(N,) bool: the constant-acceleration candidate decelerates more than |HARD_BRAKE_MPS2|
    over some planning step (speed clamped at zero)."""
    t = np.arange(steps + 1) * dt_s
    v = np.maximum(0.0, max(0.0, float(speed_mps)) + np.asarray(linear_accel)[:, None] * t)
    return (np.diff(v, axis=1) / dt_s).min(axis=1) < HARD_BRAKE_MPS2


def hit_attribution(hits: np.ndarray, agents: np.ndarray, seen: np.ndarray,
                    is_pedestrian: np.ndarray, occluder: int | None) -> np.ndarray:
    """(N, 5) per candidate, what its first overlap hits (``ATTRIBUTION`` order; zeros for a
    candidate that collides with nothing).

    Args:
        hits: (N, T, K) ``CollisionResult.hits``.
        agents: (K,) their agent indices.
        seen: (A,) bool, agents the ego saw at some observation frame.
        is_pedestrian: (A,) bool.
        occluder: agent index of the twin's added occluder, or None.
    """
    n, num_t, num_k = hits.shape
    out = np.zeros((n, len(ATTRIBUTION)))
    if num_k == 0:
        return out
    any_t = hits.any(axis=2)  # Shape: (N, T)
    collides = any_t.any(axis=1)
    first = np.argmax(any_t, axis=1)
    at_first = hits[np.arange(n), first] & collides[:, None]  # Shape: (N, K)
    share = at_first / np.maximum(1, at_first.sum(axis=1, keepdims=True))
    agents = np.asarray(agents, dtype=np.int64)
    was_seen = np.asarray(seen, bool)[agents]
    ped = np.asarray(is_pedestrian, bool)[agents]
    occ = agents == (-1 if occluder is None else int(occluder))
    out[:, 0] = share @ ~was_seen
    out[:, 1] = share @ was_seen
    out[:, 2] = share @ (ped & ~occ)
    out[:, 3] = share @ (~ped & ~occ)
    out[:, 4] = share @ occ
    return out


_ADDED_OCCLUDER = re.compile(r"A\d+")


def occluder_index(critical) -> int | None:
    """Agent index of a twin's added occluder in its recording, or None.

    ``critical`` is a ``CriticalScenario``: its ``occluder_id`` or ``augmentation.occluder_id``
    when it carries one; else, for a twin (``kind == "augmented"``), the added vehicle track:
    ``apply_augmentation`` appends the occluder then the pedestrian after the recording's own
    tracks, with ids ``A<n>`` / ``PA<n>`` (``augment.free_ids``).
    """
    rec = critical.recording
    tid = getattr(critical, "occluder_id", None)
    if tid is None:
        tid = getattr(getattr(critical, "augmentation", None), "occluder_id", None)
    if tid is not None:
        try:
            return int(rec.index_of(tid))
        except (KeyError, ValueError):
            return None
    if getattr(critical, "kind", "") != "augmented":
        return None
    ids = [str(t) for t in rec.track_ids]
    for j in range(len(ids) - 1, max(-1, len(ids) - 3), -1):  # the two added tracks
        if not rec.is_pedestrian[j] and _ADDED_OCCLUDER.fullmatch(ids[j]):
            return j
    return None


def _ego_seen(recording, scenario, settings, cache) -> np.ndarray:
    """(A,) bool: agents the ego's lidar hit at some observation frame (the identify step's
    rule, ``cobev.sensing.seen_in_window``: the pipeline's own ``"seen"`` stage, so a truth
    forecast's is reused)."""
    from cobev.sensing import seen_in_window

    return seen_in_window(recording, scenario.ego, int(scenario.frame0),
                          len(scenario.obs_frames), settings.sim.lidar, cache)


def scenario_record(result, recording=None, settings=None, *, kind: str = "all",
                    twin: bool = False, n_collide_unseen: int | None = None,
                    occluder: int | None = None, cache=None) -> ScenarioRecord:
    """The compact record of one ``ScenarioResult``.

    Args:
        result: ``evaluate_scenario``'s result (its ``methods``).
        recording: the recording it was scored on; None gives top-k, links and bytes only
            (progress, braking and attribution NaN).
        settings: the ``PipelineSettings`` it ran with (tie rule, candidates, lidar); None:
            the defaults.
        kind, twin, n_collide_unseen, occluder: from the ``CriticalScenario``
            (:func:`record_of`).
        cache: the scenario's ``StageCache`` (reuses its collisions and visibility).
    """
    from cobev.pipeline import PipelineSettings

    settings = settings if settings is not None else PipelineSettings()
    sc = result.scenario
    colliding = np.asarray(result.colliding, dtype=bool)
    c = colliding.astype(np.float64)
    n = len(colliding)
    weights = {key: (topk_weights(d.scores, d.ranking, 1, settings.tie_rule),
                     topk_weights(d.scores, d.ranking, 10, settings.tie_rule))
               for key, d in result.methods.items()}
    progress = brake = attribution = None
    ego_progress = float("nan")
    if recording is not None:
        st = recording.state_at(sc.ego, sc.frame0)
        progress = path_length(st[:2], result.candidates_world)
        cand = settings.candidates
        brake = hard_brakes(float(np.hypot(st[3], st[4])), cand.accelerations()[:, 0],
                            cand.dt_s, cand.steps).astype(np.float64)
        frames, states = recording.track(sc.ego)
        sel = np.isin(frames, np.asarray(sc.plan_frames))
        ego_progress = float(path_length(st[:2], states[sel]))
        attribution = np.zeros((n, len(ATTRIBUTION)))
        if any(w1 @ c > 0 for w1, _ in weights.values()):
            from cobev.scenarios.identify import scenario_collisions

            ckey = ("collide", recording, sc.ego, int(sc.frame0), settings.candidates)
            col = (cache.get(ckey, lambda: scenario_collisions(recording, sc, settings.candidates))
                   if cache is not None else scenario_collisions(recording, sc, settings.candidates))
            seen = _ego_seen(recording, sc, settings, cache)
            attribution = hit_attribution(col.hits, col.agents, seen, recording.is_pedestrian,
                                          occluder)
    nan5 = (float("nan"),) * len(ATTRIBUTION)
    methods = {}
    for key, d in result.methods.items():
        w1, w10 = weights[key]
        methods[key] = MethodRecord(
            top1=float(w1 @ c / max(1.0, w1.sum())),
            top10=float(w10 @ c / max(1.0, w10.sum())),
            links=len(d.links), bytes=int(d.bytes),
            progress_m=float(w1 @ progress) if progress is not None else float("nan"),
            hard_brake=float(w1 @ brake) if brake is not None else float("nan"),
            hits=tuple(float(x) for x in w1 @ attribution) if attribution is not None else nan5,
        )
    if n_collide_unseen is None:
        n_collide_unseen = -1
    return ScenarioRecord(
        key=tuple(result.key), kind=kind, twin=bool(twin), n_collide_unseen=int(n_collide_unseen),
        comm_ids=tuple(str(x) for x in sc.comm_ids), n_candidates=n,
        n_colliding=int(colliding.sum()), ego_progress_m=ego_progress, methods=methods,
    )


def record_of(critical, result, settings, cache=None) -> ScenarioRecord:
    """:func:`scenario_record` of a ``CriticalScenario`` (its recording, kind and occluder)."""
    return scenario_record(
        result, critical.recording, settings, kind=critical.table_kind,
        twin=critical.kind == "augmented", n_collide_unseen=critical.n_collide_unseen,
        occluder=occluder_index(critical), cache=cache,
    )
