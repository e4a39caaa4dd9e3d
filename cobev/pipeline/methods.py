"""The rows of Table 1 as registered methods: each turns the agents' score tables into a ranking.

A method sees a :class:`PlanInputs` (the ego's table, the available supporters' tables in
order, the ego*'s and the oracle's tables, the forecasts, the candidate set, the scenario's
neutral tie order and its seeded generator) and returns a :class:`Decision`. ``cobev evaluate``
scores every method in ``METHODS``; the dashboard's modes are the methods of
:data:`MODE_METHODS`. Adding a row is one registration; nothing else lists method names.
Methods from outside the package (``cobev evaluate --method``, ``cobev.methods`` entry points)
are registered by :mod:`cobev.pipeline.plugins`; ``docs/methods.md`` is the user's guide.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cobev.planning import FUSION_MODES, ScoreTable, channel_bytes, plan, prioritize
from cobev.planning.brake import safety_first
from cobev.planning.registry import Registry


@dataclass(frozen=True, eq=False)
class PlanInputs:
    """What a method may use in one scenario (never the ground truth of what collides).

    N is the number of candidates (64 by default), T the planning steps (10, t = 1..10 at
    10 Hz), S the number of supporters passed (0..3). Every :class:`ScoreTable` scores the same
    N candidates, index i meaning the same candidate in every table:

    - ``C``: (N, T) float32, the candidate's clearance on that agent's forecast at each step
      (Eq. 6), metres, clipped to [-d_max, d_max] (d_max = 5 m); higher = safer, negative = the
      ego's box overlaps forecast OCCUPIED cells. ``min_score()`` is (N,) min_t C.
    - ``f_o``: (N,) float32 in [0, 1], Eq. (7): the largest share, over the steps, of the
      footprint's cells forecast OCCUPIED (argmax class).
    - ``p_o``: (N,) float32 in [0, T], Eq. (8): the footprint's mean OCCUPIED probability,
      summed over the steps.
    - ``f_s``: (N,) float32 in [0, T], Eq. (9): the share of footprint cells forecast SHADOW,
      summed over the steps.
    - ``p_s``: (N,) float32 in [0, T], Eq. (10): the mean SHADOW probability, summed.

    Attributes:
        ego: the ego's ScoreTable (its own forecast).
        supporters: the available supporters' ScoreTables, in the scenario's order (sorted by
            track order); a supporter scores the ego's candidates moved into its own frame from
            the ego pose it received (with ``--pose-noise-m``) on its forecast (with
            ``--latency-ms``). A ``Decision``'s links index this tuple.
        gt_vision: the ego's table from ground-truth vision (ego*), or None if not computed
            (a method registered with ``needs="gt_vision"`` gets it).
        oracle: the table from the true future without occlusion, or None (``needs="oracle"``).
        rule: the selection rule of the ``ego+concern`` rows (``--rule``: ``more_concerned``
            or ``argmax``, ``cobev.planning.SELECTION_RULES``).
        tie_order: (N,) int64 permutation of 0..N-1 breaking equal fused scores
            (``planning.prioritize(scores, tie_order)``); the same for every method of the
            scenario.
        rng: a seeded ``numpy.random.Generator`` of the scenario. Built-in rows share one,
            drawn in METHODS order; a method from outside gets its own stream (fixed by the
            seed, the scenario and the method's name and n_com), so its draws never depend on
            which other rows run.
        caution: the ego's candidates on its own forecast with SHADOW grown by a pedestrian's
            reach counted as OCCUPIED (``planning.reach_table``), or None (``needs="caution"``).
        candidates: (N, T, 3) float64 the candidates' poses (x forward, y left, metres; yaw,
            radians counter-clockwise) at t = 1..T in the ego's frame at t = 0, or None.
        forecasts: ``cobev.pipeline.AgentForecast`` of the ego then each supporter (same order
            as ``supporters``), or None: ``.forecast.P`` (T, 4, H, W) float32 class
            probabilities and ``.forecast.M`` (T, H, W) uint8 argmax classes
            (``cobev.classes.BevClass``: EMPTY 0, OCCUPIED 1, SHADOW 2, OUT_OF_RANGE 3) on the
            agent's grid at t = 0 (160 x 160 cells of 0.5 m, agent at the centre, ``.pose``
            (3,) its world x, y, yaw), ``.sdf`` (T, H, W) float32 metres (Eq. 4). Using a
            supporter's raster means sending it: count ``planning.raster_bytes`` in
            ``Decision.bytes``.
        key: (scene, recording, frame0, ego_id) of the scenario (names it in messages).
        seed: the run's base seed (``--seed``).
    """

    ego: ScoreTable
    supporters: tuple[ScoreTable, ...]
    gt_vision: ScoreTable | None
    oracle: ScoreTable | None
    rule: str
    tie_order: np.ndarray
    rng: np.random.Generator
    caution: ScoreTable | None = None
    candidates: np.ndarray | None = None
    forecasts: tuple | None = None
    key: tuple = ()
    seed: int = 0


@dataclass(frozen=True)
class Decision:
    """A method's outcome in one scenario.

    Attributes:
        ranking: (N,) integer candidate indices, best first: a permutation of 0..N-1.
        links: supporters the method exchanged scores with, 0-based indices into
            ``PlanInputs.supporters``, each at most once (``len(links)`` is Table 1's links).
        bytes: bytes put on the channel, an integer >= 0 (``cobev.planning.channel_bytes``
            counts the built-in rows': the ego's 16-byte pose, 4 bytes per concern, 4 N per
            link of scores, 4 N more with uncertainty weights).
        scores: (N,) fused scores, higher = safer, no NaN, or None (randTraj). With scores,
            Table 1's default tie rule (``expected``) averages top-k over every order of
            equal scores; a ranking that does not sort its scores descending is scored as
            it stands.
    """

    ranking: np.ndarray
    links: tuple[int, ...]
    bytes: int
    scores: np.ndarray | None = None

    def problem(self, num_candidates: int, num_supporters: int) -> str | None:
        """Why this is not a valid decision over ``num_candidates`` candidates and
        ``num_supporters`` supporters (the field and what is wrong), or None when it is."""
        n = int(num_candidates)
        try:
            ranking = np.asarray(self.ranking)
        except Exception as exc:  # noqa: BLE001 - anything a user returns
            return f"ranking is not an array ({type(exc).__name__})"
        if ranking.shape != (n,):
            return f"ranking has shape {ranking.shape}, not ({n},)"
        if ranking.dtype.kind not in "iu":
            return f"ranking holds {ranking.dtype} values, not integer candidate indices"
        if not np.array_equal(np.sort(ranking), np.arange(n)):
            bad = sorted(set(range(n)) - set(ranking.tolist()))[:3]
            return f"ranking is not a permutation of 0..{n - 1} (missing {bad})"
        links = self.links
        if isinstance(links, str | bytes) or not isinstance(links, Sequence | np.ndarray) or any(
                isinstance(i, bool) or not isinstance(i, int | np.integer) for i in links):
            return f"links must be a sequence of supporter indices, got {links!r:.60}"
        links = [int(i) for i in links]
        out = [i for i in links if not 0 <= i < num_supporters]
        if out:
            return (f"links {out} out of range: {num_supporters} supporters "
                    f"(valid indices 0..{num_supporters - 1})" if num_supporters
                    else f"links {out} but the scenario has no supporter passed")
        if len(set(links)) != len(links):
            return f"links {links} name a supporter more than once"
        if isinstance(self.bytes, bool) or not isinstance(self.bytes, int | np.integer):
            return f"bytes must be an integer, got {type(self.bytes).__name__} {self.bytes!r:.30}"
        if self.bytes < 0:
            return f"bytes is negative ({self.bytes})"
        if self.scores is not None:
            try:
                scores = np.asarray(self.scores)
            except Exception as exc:  # noqa: BLE001 - anything a user returns
                return f"scores is not an array ({type(exc).__name__})"
            if scores.shape != (n,) or scores.dtype.kind not in "iuf":
                return f"scores must be None or ({n},) numbers, got {scores.dtype} {scores.shape}"
            if np.isnan(scores).any():
                return "scores hold NaN"
        return None


@dataclass(frozen=True)
class Method:
    """One Table 1 row.

    Attributes:
        name: the row's method name (the paper's where it has the row).
        n_com: available communicators the row assumes (the first ``n_com`` supporters).
        decide: PlanInputs -> Decision.
        needs: which extra tables it reads: ``"gt_vision"``, ``"oracle"``, ``"caution"`` or
            ``""``.
        source: where it comes from: ``""`` for the package's own rows, else the flag value
            or entry point that registered it (``cobev.pipeline.plugins``).
    """

    name: str
    n_com: int
    decide: Callable[[PlanInputs], Decision]
    needs: str = ""
    source: str = ""

    @property
    def key(self) -> tuple[str, int]:
        return (self.name, self.n_com)


#: Registered methods by (name, n_com), in the order of the table.
METHODS: Registry = Registry("method")


def register(name: str, n_com: int, needs: str = ""):
    def deco(fn: Callable[[PlanInputs], Decision]):
        METHODS.register((name, n_com))(Method(name, n_com, fn, needs))
        return fn

    return deco


def _from_plan(p) -> Decision:
    return Decision(p.ranking, tuple(p.links), int(p.bytes), p.scores)


def _fused(mode: str, n_com: int | None = None, rule: str | None = None,
           selected: Callable[[PlanInputs], Sequence[int]] | None = None):
    def decide(x: PlanInputs) -> Decision:
        sups = list(x.supporters if n_com is None else x.supporters[:n_com])
        sel = None if selected is None else selected(x)
        return _from_plan(plan(x.ego, sups, mode, rule or x.rule, selected=sel,
                               tie_order=x.tie_order))

    return decide


def _alone(table_of: Callable[[PlanInputs], ScoreTable]):
    def decide(x: PlanInputs) -> Decision:
        return _from_plan(plan(table_of(x), [], "ego", tie_order=x.tie_order))

    return decide


register("ego", 0)(_alone(lambda x: x.ego))


@register("ego+uncertainty", 0)
def _ego_uncertainty(x: PlanInputs) -> Decision:
    """Control: the ego alone with its own uncertainty weights, Eq. (15) with no supporter,
    F_i = u_{e,i} min_t C^t_{e,i}, u of Eq. (16) from the ego's own f_o, p_o, f_s, p_s (the
    paper's uncertainty-aware fusion when no link is selected). Zero links, zero bytes."""
    return _from_plan(plan(x.ego, [], "uncertainty", selected=(), tie_order=x.tie_order))


@register("ego+caution", 0, needs="caution")
def _ego_caution(x: PlanInputs) -> Decision:
    """Control: the cautious ego; a pedestrian may emerge from any SHADOW cell within its reach
    in the 1 s horizon: F_i = min_t C'^t_i, C' the ego's costmap values (Eq. 4-6) on
    OCCUPIED U {cells within 1.5 m of SHADOW} (``cobev.planning.caution.reach_obstacles``,
    ``PEDESTRIAN_REACH_M``). Zero links, zero bytes."""
    scores = x.caution.min_score().astype(np.float64)
    return Decision(prioritize(scores, x.tie_order), (), 0, scores)


@register("randTraj", 0)
def _rand_traj(x: PlanInputs) -> Decision:
    """A uniformly random ranking of the candidates."""
    return Decision(x.rng.permutation(x.ego.num_candidates), (), 0)


@register("rand", 1)
def _rand(x: PlanInputs) -> Decision:
    """The ego plus one supporter drawn at random (no concern exchanged)."""
    if not x.supporters:
        return _alone(lambda y: y.ego)(x)
    pick = int(x.rng.integers(len(x.supporters)))
    p = plan(x.ego, list(x.supporters), "selective", selected=[pick], tie_order=x.tie_order)
    n = x.ego.num_candidates
    return Decision(p.ranking, (pick,), channel_bytes(FUSION_MODES["naive"], 1, 1, n), p.scores)


register("ego+all", 3)(_fused("naive"))
register("ego*", 0, needs="gt_vision")(_alone(lambda x: x.gt_vision))
for _mode, _name in (("selective", "ego+concern"), ("uncertainty", "ego+concern+uncertainty")):
    for _n in (1, 2, 3):
        register(_name, _n)(_fused(_mode, _n))
register("oracle", 0, needs="oracle")(_alone(lambda x: x.oracle))
for _rule in ("argmax", "more_concerned"):
    for _mode, _name in (("selective", "ego+concern"), ("uncertainty", "ego+concern+uncertainty")):
        for _n in (1, 2, 3):
            register(f"{_name}[{_rule}]", _n)(_fused(_mode, _n, rule=_rule))
register("ego+all+uncertainty", 3)(
    _fused("uncertainty", selected=lambda x: range(len(x.supporters)))
)
for _n in (1, 2, 3):  # our normalised reading of Eq. (15), beside the paper's
    register("ego+concern+uncertainty-norm", _n)(_fused("uncertainty_norm", _n))


def _brake(x: PlanInputs, scores: np.ndarray, links: tuple[int, ...], nbytes: int) -> Decision:
    if x.candidates is None:
        raise ValueError(f"the +brake rows need the candidates' poses (PlanInputs.candidates) "
                         f"for scenario {x.key}")
    ranking, out = safety_first(scores, x.candidates, x.tie_order)
    return Decision(ranking, links, nbytes, out)


@register("ego+brake", 0)
def _ego_brake(x: PlanInputs) -> Decision:
    """Control: the ego alone, safety first among near-equal candidates
    (``cobev.planning.brake``): among the candidates within 0.1 m of its best min_t C, the
    shortest path (hardest braking) first. Zero links, zero bytes."""
    return _brake(x, x.ego.min_score().astype(np.float64), (), 0)


def _fused_brake(base: Callable[[PlanInputs], Decision]):
    def decide(x: PlanInputs) -> Decision:
        """A fusion row with the +brake rule on its fused scores per agent (the sum over the
        ego and its links divided by their number, so the 0.1 m band means the same)."""
        d = base(x)
        return _brake(x, np.asarray(d.scores, np.float64) / (1 + len(d.links)), d.links,
                      d.bytes)

    return decide


register("ego+all+brake", 3)(_fused_brake(_fused("naive")))
register("ego+concern+brake", 3)(_fused_brake(_fused("selective", 3)))


#: The single-agent controls (no communication): every collaborative gain is measured against
#: the best of them (DESIGN section 4, "Controls and costs").
CONTROLS: tuple[tuple[str, int], ...] = (
    ("ego", 0), ("ego+uncertainty", 0), ("ego+caution", 0), ("ego+brake", 0))

#: The dashboard's modes (``cobev.pipeline.MODES``) as methods over every available supporter
#: (``n``): mode -> n -> (method, n_com). ``cobev.pipeline.plugins`` adds one per method from
#: outside, with ``MODES`` and ``MODE_LABELS``.
MODE_METHODS = {
    "ego": lambda n: ("ego", 0),
    "naive": lambda n: ("ego+all", 3),
    "selective": lambda n: ("ego+concern", max(1, n)),
    "uncertainty": lambda n: ("ego+concern+uncertainty", max(1, n)),
    "ego*": lambda n: ("ego*", 0),
    "brake": lambda n: ("ego+brake", 0),
}


def decide_all(keys: Sequence[tuple[str, int]], x: PlanInputs) -> dict[tuple[str, int], Decision]:
    """Decisions of the methods ``keys`` (drawn in METHODS order, so the random rows do not
    depend on which other rows are asked for)."""
    want = set(keys)
    out = {}
    for key, m in METHODS.items():
        if m.name in ("randTraj", "rand") or key in want:
            d = m.decide(x)  # the random rows always draw, keeping the generator's sequence
            if key in want:
                out[key] = d
    return out
