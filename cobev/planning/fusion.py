"""Eq. (11)-(17): concern, communicator selection, score fusion, prioritisation, channel bytes.

Agent 0 is always the ego; supporters are numbered 0..S-1 in the order given. Plug-ins by name:
``SELECTION_RULES`` (``argmax``, ``more_concerned``) and ``FUSION_MODES`` (``ego``, ``naive``,
``selective``, ``uncertainty``, and our normalised reading ``uncertainty_norm``).

Bytes on the channel (float32 everywhere, ``ChannelConfig``): when any supporter is involved the
ego broadcasts its pose and speed once (x, y, yaw, speed: 16 bytes); for the modes that select,
every available supporter broadcasts its concern w (4 bytes each); then each link carries the N
candidate scores min_t C (4 N bytes) and, for uncertainty-aware fusion, the N weights u that the
supporter computes from its own f_o, p_o, f_s, p_s (4 N bytes: one value per candidate, not the
four terms, since Eq. (16) needs only the supporter's own terms). ``raster_bytes`` is the cost of
sharing the forecast rasters instead (the collaborative-perception baseline).
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cobev.planning.extract import ScoreTable
from cobev.planning.registry import Registry

SELECTION_RULES = Registry("selection rule")
FUSION_MODES = Registry("fusion mode")


def concern(table: ScoreTable) -> float:
    """Eq. (11): concern w = sum_i p_o^i, one scalar per agent."""
    return float(np.sum(table.p_o, dtype=np.float64))


@SELECTION_RULES.register("argmax")
def select_argmax(concerns: np.ndarray) -> tuple[int, ...]:
    """Eq. (12): a_bar = argmax_{a in all} w_a (ego = index 0 of ``concerns``).

    Returns the selected supporter (0-based among supporters) or ``()`` when the ego itself is
    the most concerned (ties go to the ego, then to the lower supporter index).
    """
    concerns = np.asarray(concerns, dtype=np.float64)
    best = int(np.argmax(concerns))
    return () if best == 0 or concerns[best] <= concerns[0] else (best - 1,)


@SELECTION_RULES.register("more_concerned")
def select_more_concerned(concerns: np.ndarray) -> tuple[int, ...]:
    """Our multi-link reading of Eq. (12): every supporter whose concern exceeds the ego's own.

    This is the rule that can produce Table 1's link counts above one (1.348 with two
    available supporters, 2.080 with three; DESIGN.md section 4).
    """
    concerns = np.asarray(concerns, dtype=np.float64)
    return tuple(int(i) for i in np.nonzero(concerns[1:] > concerns[0])[0])


def fuse_sum(tables: Sequence[ScoreTable]) -> np.ndarray:
    """Eq. (13)/(14): F_i = sum_a min_t C^t_{a,i} over the given agents; (N,) float64."""
    return np.sum([t.min_score().astype(np.float64) for t in tables], axis=0)


def uncertainty_weight(table: ScoreTable) -> np.ndarray:
    """Eq. (16): uncertainty weight u = (1 + f_o)(1 + p_o) / ((1 + f_s)(1 + p_s)); (N,)."""
    f_o, p_o, f_s, p_s = (np.asarray(x, np.float64) for x in (table.f_o, table.p_o, table.f_s, table.p_s))
    return (1.0 + f_o) * (1.0 + p_o) / ((1.0 + f_s) * (1.0 + p_s))


def fuse_uncertainty(tables: Sequence[ScoreTable]) -> np.ndarray:
    """Eq. (15): F_i = sum_a u_{a,i} min_t C^t_{a,i} over the given agents; (N,) float64."""
    return np.sum([uncertainty_weight(t) * t.min_score() for t in tables], axis=0)


def fuse_uncertainty_normalized(tables: Sequence[ScoreTable]) -> np.ndarray:
    """A second reading of Eq. (15), not the paper's: the u-weighted *mean* of the agents' scores,
    F_i = sum_a u_{a,i} min_t C_{a,i} / sum_a u_{a,i}; (N,) float64.

    Eq. (15) as printed multiplies every score by u, so where all agents agree a candidate is
    safe (C > 0) a larger u (more forecast occupancy under the footprint) makes it rank *safer*.
    Normalising keeps u's stated role, letting confident agents assert themselves over uncertain
    ones, without rewarding occupancy; with one agent it reduces to min_t C.
    """
    u = np.stack([uncertainty_weight(t) for t in tables])  # Shape: (agents, N)
    c = np.stack([t.min_score().astype(np.float64) for t in tables])
    return np.sum(u * c, axis=0) / np.sum(u, axis=0)


def prioritize(fused: np.ndarray, tie_order: np.ndarray | None = None) -> np.ndarray:
    """Eq. (17): candidate indices sorted by fused score, highest (safest) first.

    Equal scores are frequent (SDF values are quantised to the grid, and min over the footprint
    and over time saturates next to a close obstacle), so the tie rule matters: by default ties
    keep candidate order (lower index first, which in our candidate set means harder braking,
    a bias toward the safest maneuver); ``tie_order`` (a permutation of the candidates, e.g.
    ``seeded_tie_order``) breaks them by position in it instead, the neutral choice that
    ``cobev evaluate`` and the dashboard use.
    """
    fused = np.asarray(fused, dtype=np.float64)
    if tie_order is None:
        return np.argsort(-fused, kind="stable")
    position = np.empty(len(fused), dtype=np.int64)
    position[np.asarray(tie_order)] = np.arange(len(fused))
    return np.lexsort((position, -fused))


def seeded_tie_order(key: tuple, num_candidates: int, seed: int = 0) -> np.ndarray:
    """A random permutation of the candidates fixed by ``seed`` and a scenario ``key`` (e.g.
    (scene, recording, frame0, ego_id)): the same in every run and for every method."""
    words = [int(seed) & 0xFFFFFFFF, 0x7E5] + [zlib.crc32(str(k).encode()) for k in key]
    return np.random.default_rng(np.random.SeedSequence(words)).permutation(num_candidates)


def brake_first_tie_order(accelerations: np.ndarray) -> np.ndarray:
    """The "brake-first" tie order: candidates by linear acceleration, lowest (hardest braking)
    first, then by |angular acceleration|, then by angular acceleration.

    Among plans the costmap cannot tell apart (a straight lane beside a parallel truck gives
    every straight candidate the same clearance, whatever its speed), the slowest comes first:
    the conservative planner's prior, and a strong one on twins whose danger only braking
    avoids. The neutral ``seeded_tie_order`` is the default; this rule is the diagnostic that
    measures how much of the blind ego's rate is its tie rule (``PipelineSettings.tie_rule``).

    Args:
        accelerations: (N, 2) (linear, angular) of each candidate
            (``CandidateConfig.accelerations()``).
    """
    acc = np.asarray(accelerations, dtype=np.float64)
    return np.lexsort((acc[:, 1], np.abs(acc[:, 1]), acc[:, 0]))


#: Tie rules of ``PipelineSettings.tie_rule``. ``"expected"`` (the default) ranks like
#: ``"seeded"`` (the dashboard and every ranking keep the neutral seeded order) but Table 1's
#: top-k is the exact expectation over all orders of tied candidates
#: (``cobev.evaluation.metrics.topk_weights``); ``"seeded"`` and ``"brake-first"`` score the
#: ranking as it is.
TIE_RULES = ("seeded", "brake-first", "expected")


@dataclass(frozen=True)
class FusionMode:
    """A fusion plug-in.

    Attributes:
        name: registry key.
        participants: ``"ego"`` (no supporter), ``"all"`` (every available supporter, no
            selection, Eq. 13) or ``"selected"`` (ego + the selection rule's choice, Eq. 14/15).
        combine: tables (ego first) -> (N,) fused scores.
        sends_weights: links also carry the N uncertainty weights u.
    """

    name: str
    participants: str
    combine: Callable[[Sequence[ScoreTable]], np.ndarray]
    sends_weights: bool = False


for _mode in (
    FusionMode("ego", "ego", fuse_sum),
    FusionMode("naive", "all", fuse_sum),
    FusionMode("selective", "selected", fuse_sum),
    FusionMode("uncertainty", "selected", fuse_uncertainty, sends_weights=True),
    FusionMode("uncertainty_norm", "selected", fuse_uncertainty_normalized, sends_weights=True),
):
    FUSION_MODES.register(_mode.name)(_mode)


@dataclass(frozen=True)
class ChannelConfig:
    """Sizes of what crosses the channel, bytes.

    Attributes:
        pose_bytes: the ego's broadcast pose and speed (4 float32).
        concern_bytes: one supporter's concern w.
        score_bytes: one candidate score.
        weight_bytes: one candidate's uncertainty weight u.
    """

    pose_bytes: int = 16
    concern_bytes: int = 4
    score_bytes: int = 4
    weight_bytes: int = 4


@dataclass(frozen=True)
class Plan:
    """The ego's decision.

    Attributes:
        scores: (N,) float64 fused scores, higher = safer.
        ranking: (N,) int candidate indices, best first (Eq. 17).
        links: selected supporters (0-based among supporters), ascending.
        concerns: (1 + S,) float64 w of the ego then each supporter (Eq. 11).
        bytes: bytes on the channel (ChannelConfig).
    """

    scores: np.ndarray
    ranking: np.ndarray
    links: tuple[int, ...]
    concerns: np.ndarray
    bytes: int


def channel_bytes(
    mode: FusionMode, num_supporters: int, num_links: int, num_candidates: int,
    channel: ChannelConfig = ChannelConfig(),
) -> int:
    """Bytes the plan puts on the channel (module docstring)."""
    if mode.participants == "ego" or num_supporters == 0:
        return 0
    total = channel.pose_bytes
    if mode.participants == "selected":
        total += num_supporters * channel.concern_bytes
    per_link = num_candidates * (channel.score_bytes + (channel.weight_bytes if mode.sends_weights else 0))
    return total + num_links * per_link


def raster_bytes(horizon: int, rows: int, cols: int, encoding: str = "float16") -> int:
    """Bytes of one agent's forecast rasters on one link, the collaborative-perception baseline.

    ``float16``: P as T x H x W x 4 half floats; ``uint8``: M as one byte per cell;
    ``2bit``: M packed at two bits per cell (four classes).
    """
    cells = horizon * rows * cols
    if encoding == "float16":
        return cells * 4 * 2
    if encoding == "uint8":
        return cells
    if encoding == "2bit":
        return math.ceil(cells * 2 / 8)
    raise KeyError(f"unknown raster encoding {encoding!r}; known: float16, uint8, 2bit")


def plan(
    ego: ScoreTable, supporters: Sequence[ScoreTable], mode: str = "uncertainty",
    rule: str = "more_concerned", selected: Sequence[int] | None = None,
    channel: ChannelConfig = ChannelConfig(), tie_order: np.ndarray | None = None,
) -> Plan:
    """Eq. (11)-(17): select communicators, fuse their scores with the ego's, rank.

    Args:
        ego: the ego's own ScoreTable.
        supporters: the available supporters' tables (any order).
        mode: name in FUSION_MODES.
        rule: name in SELECTION_RULES (used by the ``selected`` modes).
        selected: override the rule with these supporter indices (e.g. a random communicator).
        channel: byte sizes.
        tie_order: how equal fused scores are ordered (``prioritize``).
    """
    fm: FusionMode = FUSION_MODES.get_named(mode)
    concerns = np.array([concern(ego)] + [concern(s) for s in supporters], dtype=np.float64)
    if fm.participants == "ego":
        links: tuple[int, ...] = ()
    elif fm.participants == "all":
        links = tuple(range(len(supporters)))
    elif selected is not None:
        links = tuple(sorted(int(i) for i in selected))
    else:
        links = tuple(sorted(SELECTION_RULES.get_named(rule)(concerns)))
    scores = fm.combine([ego] + [supporters[i] for i in links])
    n = ego.num_candidates
    return Plan(
        scores=scores, ranking=prioritize(scores, tie_order), links=links, concerns=concerns,
        bytes=channel_bytes(fm, len(supporters), len(links), n, channel),
    )
