"""The ego footprint in an agent's grid, computed once per pose pair (Eq. 5); the scores (Eq. 6-10)
are ``cobev.planning.footprint_scores``, the one extraction path of the project.

Part of ``cobev.pipeline`` (see its docstring).
"""

from __future__ import annotations

import numpy as np

from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.pipeline.types import TOP_K
from cobev.planning import (
    FootprintPlan,
    candidates_in_agent_frame,
    footprint_scores,  # noqa: F401 - re-exported by cobev.pipeline
    plan_footprint,
)
from cobev.scenarios.candidates import CandidateConfig, make_candidates
from cobev.scenarios.windows import Scenario


def footprint_plan(
    candidates_ego: np.ndarray,
    ego_pose_world: np.ndarray,
    agent_pose_world: np.ndarray,
    sim: SimConfig,
    ego_length: float,
    ego_width: float,
) -> FootprintPlan:
    """Where the ego's candidates fall in agent a's grid (Eq. 5), once per pair of poses."""
    poses = candidates_in_agent_frame(candidates_ego, ego_pose_world, agent_pose_world)
    return plan_footprint(poses, sim.grid, ego_length, ego_width)


def candidates_ego(recording: Recording, scenario: Scenario, cfg: CandidateConfig) -> np.ndarray:
    """(N, T, 3) the ego's candidates in its frame at t = 0 (from its speed there)."""
    st = recording.state_at(scenario.ego, scenario.frame0)
    if st is None:
        raise ValueError(f"ego {scenario.ego_id} is absent at frame {scenario.frame0}")
    return make_candidates(float(np.hypot(st[3], st[4])), cfg)


def topk_collision(colliding: np.ndarray, ranking: np.ndarray, ks=TOP_K) -> dict[int, float]:
    """k -> share of the k best-ranked candidates that collide (DESIGN.md section 4)."""
    return {int(k): float(np.mean(colliding[ranking[:k]])) for k in ks}
