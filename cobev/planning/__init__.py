"""Overcome, part 2: SDF costmaps, distributed extraction, selection and fusion (Eq. 4-17).

See README.md.
"""

from cobev.planning.caution import (
    CAUTION_LAMBDA_M,
    PEDESTRIAN_REACH_M,
    caution_scores,
    reach_obstacles,
    reach_table,
)
from cobev.planning.costmap import D_MAX_M, sdf
from cobev.planning.extract import (
    CONTACT_MARGIN_M,
    EXTRACTION_STRATEGIES,
    FootprintPlan,
    FootprintValues,
    ScoreTable,
    candidates_in_agent_frame,
    extract_scores,
    footprint_cells,
    footprint_scores,
    plan_footprint,
    score_candidates,
)
from cobev.planning.fusion import (
    FUSION_MODES,
    SELECTION_RULES,
    TIE_RULES,
    ChannelConfig,
    FusionMode,
    Plan,
    brake_first_tie_order,
    channel_bytes,
    concern,
    fuse_sum,
    fuse_uncertainty,
    plan,
    prioritize,
    raster_bytes,
    seeded_tie_order,
    uncertainty_weight,
)

__all__ = [
    "CAUTION_LAMBDA_M", "PEDESTRIAN_REACH_M", "caution_scores", "reach_obstacles", "reach_table",
    "CONTACT_MARGIN_M", "D_MAX_M", "EXTRACTION_STRATEGIES", "FootprintPlan", "FootprintValues",
    "footprint_scores", "plan_footprint", "FUSION_MODES", "SELECTION_RULES", "TIE_RULES", "ChannelConfig",
    "FusionMode", "Plan", "ScoreTable", "brake_first_tie_order", "candidates_in_agent_frame", "channel_bytes", "concern",
    "extract_scores", "footprint_cells", "fuse_sum", "fuse_uncertainty", "plan", "prioritize", "seeded_tie_order",
    "raster_bytes", "score_candidates", "sdf", "uncertainty_weight",
]
