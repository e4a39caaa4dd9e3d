"""The rows of Table 1 as registered methods: each turns the agents' score tables into a ranking.

A method sees a :class:`PlanInputs` (the ego's table, the available supporters' tables in
order, the ego*'s and the oracle's tables, the scenario's neutral tie order and its seeded
generator) and returns a :class:`Decision`. ``cobev evaluate`` scores every method in
``METHODS``; the dashboard's modes are the methods of :data:`MODE_METHODS`. Adding a row is one
registration; nothing else lists method names.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cobev.planning import FUSION_MODES, ScoreTable, channel_bytes, plan, prioritize
from cobev.planning.registry import Registry


@dataclass(frozen=True, eq=False)
class PlanInputs:
    """What a method may use in one scenario.

    Attributes:
        ego: the ego's ScoreTable.
        supporters: the available supporters' ScoreTables, in the scenario's order.
        gt_vision: the ego's table from ground-truth vision (ego*), or None if not computed.
        oracle: the table from the true future without occlusion, or None.
        caution: the ego's candidates on its own forecast with SHADOW grown by a pedestrian's
            reach counted as OCCUPIED (``planning.reach_table``), or None if not computed.
        rule: the selection rule of the ``ego+concern`` rows.
        tie_order: (N,) permutation breaking equal fused scores (``planning.prioritize``).
        rng: the scenario's generator for the random baselines (drawn in METHODS order).
    """

    ego: ScoreTable
    supporters: tuple[ScoreTable, ...]
    gt_vision: ScoreTable | None
    oracle: ScoreTable | None
    rule: str
    tie_order: np.ndarray
    rng: np.random.Generator
    caution: ScoreTable | None = None


@dataclass(frozen=True)
class Decision:
    """A method's outcome in one scenario.

    Attributes:
        ranking: (N,) candidate indices, best first.
        links: supporters used (0-based among the available ones).
        bytes: bytes on the channel.
        scores: (N,) fused scores, or None (randTraj).
    """

    ranking: np.ndarray
    links: tuple[int, ...]
    bytes: int
    scores: np.ndarray | None = None


@dataclass(frozen=True)
class Method:
    """One Table 1 row.

    Attributes:
        name: the row's method name (the paper's where it has the row).
        n_com: available communicators the row assumes (the first ``n_com`` supporters).
        decide: PlanInputs -> Decision.
        needs: which extra tables it reads: ``"gt_vision"``, ``"oracle"``, ``"caution"`` or
            ``""``.
    """

    name: str
    n_com: int
    decide: Callable[[PlanInputs], Decision]
    needs: str = ""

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

#: The single-agent controls (no communication): every collaborative gain is measured against
#: the best of them (DESIGN section 4, "Controls and costs").
CONTROLS: tuple[tuple[str, int], ...] = (("ego", 0), ("ego+uncertainty", 0), ("ego+caution", 0))

#: The dashboard's modes (``cobev.pipeline.MODES``) as methods over every available supporter.
MODE_METHODS = {
    "ego": lambda n: ("ego", 0),
    "naive": lambda n: ("ego+all", 3),
    "selective": lambda n: ("ego+concern", max(1, n)),
    "uncertainty": lambda n: ("ego+concern+uncertainty", max(1, n)),
    "ego*": lambda n: ("ego*", 0),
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
