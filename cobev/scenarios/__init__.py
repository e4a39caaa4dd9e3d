"""Identify and augment communication-critical scenarios (paper sections "Identify", "Augment").

Public API (contracts in docs/architecture.md; see README.md beside this file).
"""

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
from cobev.scenarios.twins import FAMILIES, make_twin, twin_seed
from cobev.scenarios.windows import (
    Scenario,
    WindowConfig,
    make_scenario,
    make_scenarios,
    scenario_rng,
)

# Not public API: the target-id wrapper of the parallel family (the dashboard's "Generate
# adversarial" button, older tests). The rejection sampler (``adversary.sample_augmentation``,
# ``AdversaryConfig``) stays private, the peer of benchmarks/bench_augment.py.
from cobev.scenarios.adversary import generate_augmentation  # noqa: E402, F401  isort: skip

__all__ = [
    "FAMILIES",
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
    "identify",
    "make_candidates",
    "make_scenario",
    "make_scenarios",
    "make_twin",
    "mine",
    "obb_overlap",
    "scenario_rng",
    "target_scenario",
    "twin_seed",
    "write_augmented_root",
    "write_histogram",
]
