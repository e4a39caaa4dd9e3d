"""Identify and augment communication-critical scenarios (paper sections "Identify", "Augment").

Public API (contracts in docs/architecture.md; see README.md beside this file).
"""

from cobev.scenarios.adversary import AdversaryConfig, generate_augmentation
from cobev.scenarios.augment import (
    Augmentation,
    AugmentationError,
    apply_augmentation,
    write_augmented_root,
)
from cobev.scenarios.candidates import CandidateConfig, make_candidates
from cobev.scenarios.checks import check_augmentation, target_scenario
from cobev.scenarios.collisions import CollisionResult, candidate_collisions, obb_overlap
from cobev.scenarios.histogram import write_histogram
from cobev.scenarios.identify import Criticality, identify
from cobev.scenarios.mining import MiningConfig, mine
from cobev.scenarios.windows import Scenario, WindowConfig, make_scenario, make_scenarios

__all__ = [
    "AdversaryConfig",
    "Augmentation",
    "AugmentationError",
    "CandidateConfig",
    "CollisionResult",
    "Criticality",
    "MiningConfig",
    "Scenario",
    "WindowConfig",
    "apply_augmentation",
    "candidate_collisions",
    "check_augmentation",
    "generate_augmentation",
    "identify",
    "make_candidates",
    "make_scenario",
    "make_scenarios",
    "mine",
    "obb_overlap",
    "target_scenario",
    "write_augmented_root",
    "write_histogram",
]
