"""Identify communication-critical scenarios (paper section "Identify").

Per scenario: give the ego the N = 64 candidates from its speed at ``frame0``, move them into
the world with its pose, find the candidates whose box overlaps another agent's true box during
the planning window, and among the agents hit, those the ego's lidar hit at no observation frame
(unseen, DESIGN.md section 4). For each supporter, which of those unseen agents it saw at some
observation frame: communication with it could resolve the danger.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.geometry import se2_matrix, transform_poses
from cobev.scenarios.candidates import CandidateConfig, make_candidates
from cobev.scenarios.collisions import CollisionResult, candidate_collisions
from cobev.scenarios.windows import Scenario
from cobev.sensing import seen_during

_SIM = SimConfig()
_CAND = CandidateConfig()


@dataclass(frozen=True, eq=False)
class Criticality:
    """What the ego's candidates hit in one scenario, and who could have told it.

    Attributes:
        scene, recording, frame0, ego_id, comm_ids: the scenario's identity.
        n_candidates: N, candidates tested.
        n_collide: candidates overlapping any agent at some planning step.
        n_collide_unseen: candidates overlapping an agent the ego saw at no observation frame
            (the x axis of Figure 4).
        collider_ids: track ids hit by >= 1 candidate, sorted.
        unseen_collider_ids: the subset the ego never saw, sorted.
        resolvable_by: supporter track id -> the unseen colliders it saw at >= 1 observation
            frame (every supporter is a key, possibly with an empty tuple).
        candidate_collides: (N,) bool, candidate overlaps any agent.
        candidate_collides_unseen: (N,) bool, candidate overlaps an unseen agent.
    """

    scene: str
    recording: str
    frame0: int
    ego_id: str
    comm_ids: tuple[str, ...]
    n_candidates: int
    n_collide: int
    n_collide_unseen: int
    collider_ids: tuple[str, ...]
    unseen_collider_ids: tuple[str, ...]
    resolvable_by: dict[str, tuple[str, ...]] = field(default_factory=dict)
    candidate_collides: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    candidate_collides_unseen: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))

    @property
    def resolvable(self) -> bool:
        """True when at least one unseen collider was seen by at least one supporter."""
        return any(len(v) for v in self.resolvable_by.values())

    def to_row(self) -> dict:
        """A flat CSV row (lists joined with ``;``; resolvable_by as ``comm:id|id;comm:``)."""
        return {
            "scene": self.scene,
            "recording": self.recording,
            "frame0": int(self.frame0),
            "ego_id": self.ego_id,
            "comm_ids": ";".join(self.comm_ids),
            "n_candidates": int(self.n_candidates),
            "n_collide": int(self.n_collide),
            "n_collide_unseen": int(self.n_collide_unseen),
            "collider_ids": ";".join(self.collider_ids),
            "unseen_collider_ids": ";".join(self.unseen_collider_ids),
            "resolvable_by": ";".join(f"{k}:{'|'.join(v)}" for k, v in self.resolvable_by.items()),
            "n_resolvable": len({i for v in self.resolvable_by.values() for i in v}),
        }


def ego_candidates_world(
    recording: Recording, scenario: Scenario, cand_cfg: CandidateConfig
) -> np.ndarray:
    """(N, T, 3) world-frame candidate poses of the scenario's ego (speed and pose at frame0)."""
    st = recording.state_at(scenario.ego, scenario.frame0)
    if st is None:
        raise ValueError(
            f"ego {scenario.ego_id} is absent at frame {scenario.frame0} of "
            f"{recording.scene}/{recording.name}"
        )
    speed = float(np.hypot(st[3], st[4]))
    local = make_candidates(speed, cand_cfg)
    return transform_poses(se2_matrix(*st[:3]), local)


def scenario_collisions(
    recording: Recording, scenario: Scenario, cand_cfg: CandidateConfig = _CAND
) -> CollisionResult:
    """Collisions of the ego's candidates over the planning frames (steps must match frames)."""
    if cand_cfg.steps != len(scenario.plan_frames):
        raise ValueError(
            f"CandidateConfig.steps = {cand_cfg.steps} but the scenario plans "
            f"{len(scenario.plan_frames)} frames"
        )
    world = ego_candidates_world(recording, scenario, cand_cfg)
    ego = scenario.ego
    return candidate_collisions(
        world, float(recording.length[ego]), float(recording.width[ego]), recording,
        scenario.plan_frames, exclude=ego,
    )


def identify(
    recording: Recording,
    scenario: Scenario,
    sim_cfg: SimConfig = _SIM,
    cand_cfg: CandidateConfig = _CAND,
    lazy: bool = True,
) -> Criticality:
    """Criticality of one scenario.

    Collisions are computed first; visibility (the expensive part: one lidar scan per observation
    frame for the ego and each supporter) only when some candidate hits something, unless
    ``lazy`` is False (the benchmark's worst case). The result is the same either way.
    """
    col = scenario_collisions(recording, scenario, cand_cfg)
    if not lazy:
        for a in (scenario.ego, *scenario.comm):
            seen_during(recording, a, scenario.obs_frames, sim_cfg.lidar)
    ids = recording.track_ids
    per_agent = col.collides  # Shape: (N, K)
    hit_any = per_agent.any(axis=0)  # Shape: (K,)
    n = per_agent.shape[0]
    empty = np.zeros(n, dtype=bool)
    if not hit_any.any():
        return Criticality(
            recording.scene, recording.name, scenario.frame0, scenario.ego_id, scenario.comm_ids,
            n, 0, 0, (), (), {c: () for c in scenario.comm_ids}, empty, empty,
        )
    colliders = col.agents[hit_any]
    ego_seen = seen_during(recording, scenario.ego, scenario.obs_frames, sim_cfg.lidar)
    unseen_mask = ~ego_seen[col.agents] & hit_any  # Shape: (K,)
    unseen = col.agents[unseen_mask]
    resolvable: dict[str, tuple[str, ...]] = {}
    for c, cid in zip(scenario.comm, scenario.comm_ids, strict=True):
        if len(unseen):
            seen_c = seen_during(recording, c, scenario.obs_frames, sim_cfg.lidar)
            resolvable[cid] = tuple(sorted(str(ids[a]) for a in unseen if seen_c[a]))
        else:
            resolvable[cid] = ()
    cand_any = per_agent.any(axis=1)
    cand_unseen = per_agent[:, unseen_mask].any(axis=1)
    return Criticality(
        scene=recording.scene,
        recording=recording.name,
        frame0=int(scenario.frame0),
        ego_id=scenario.ego_id,
        comm_ids=scenario.comm_ids,
        n_candidates=n,
        n_collide=int(cand_any.sum()),
        n_collide_unseen=int(cand_unseen.sum()),
        collider_ids=tuple(sorted(str(ids[a]) for a in colliders)),
        unseen_collider_ids=tuple(sorted(str(ids[a]) for a in unseen)),
        resolvable_by=resolvable,
        candidate_collides=cand_any,
        candidate_collides_unseen=cand_unseen,
    )
