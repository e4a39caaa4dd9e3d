"""The cautious single-agent control: the ego treats SHADOW near its path as a possible pedestrian.

``ego+caution`` (Table 1) is the reach rule, :func:`reach_obstacles` / :func:`reach_table`: a
pedestrian hidden anywhere in SHADOW can be anywhere within ``PEDESTRIAN_REACH_M`` = 1.5 m of it
within the 1 s horizon (1.5 m/s, a brisk walk, x 1 s; fixed a priori), so those cells count as
OCCUPIED and the ego ranks its candidates by min_t C on that costmap (Eq. 4-6). With no SHADOW
it is the ego's own ranking. Cost: one extra SDF and extraction on the ego's forecast.

Below, the footprint-only reading, :func:`caution_scores`, kept as a named alternative:

The standard occlusion-aware baseline (DESIGN.md section 4, "Controls and costs"): space the ego
cannot see may hide a road user, so a plan that drives into it is treated as a plan that drives
into an obstacle. It is Eq. (4)-(6) with SHADOW added to OCCUPIED, as far as the ego's own
:class:`~cobev.planning.extract.ScoreTable` can express it (no extra forecast, raster or
extraction: the terms are already there):

    F_i = min_t C_i^t                              if f_s,i = 0
    F_i = min( min_t C_i^t , -lambda * f_s,i )     if f_s,i > 0

with C the ego's costmap values (Eq. 6) and f_s,i = sum_t M_shadow^t[S_i^t]_avg (Eq. 9), the
ego forecast's SHADOW share under candidate i's footprint summed over the T steps (the argmax
class, as Eq. 4 counts OCCUPIED by the argmax; a step with the whole box in shadow adds 1).

- Any footprint cell in SHADOW at any step makes the plan a contact (F <= 0, as a box over an
  OCCUPIED cell centre scores below zero), so **every plan that enters shadow ranks below every
  shadow-free plan without a forecast contact**, whatever their clearances and for any
  lambda > 0.
- Among shadow-free plans F is the ego's own score (Eq. 13 with the ego alone), so with no
  SHADOW under any footprint the ranking is exactly the ego's (same tie order).
- lambda stands in for the penetration depth that an occupied cell would give and orders the
  shadowed plans: more shadow ranks lower, and a shadowed plan is compared with a forecast
  contact of depth lambda * f_s. Default ``CAUTION_LAMBDA_M`` = 0.15 m per full-footprint step
  = 1.5 m/s x 0.1 s: how far a walking pedestrian (1.2-1.5 m/s are the usual design walking
  speeds; we take the brisk end) moves in one 0.1 s planning step, so lambda * f_s is how far a
  pedestrian hidden in the shadow could walk into the ego's box while the box is in that
  shadow (at most 1.5 m over the 1 s horizon). Chosen from that reasoning before any
  evaluation, not tuned.

Limits: only the shadow *under* the footprint counts; the forecast's shadow is the one the scene
casts from the ego's t = 0 pose, so a pedestrian who steps out of it into visible space is not
covered (on the parallel twins, the truck's shadow lies beside the lane and the pedestrian meets
the ego in the open: this rule then leaves the ego's top-1 unchanged). A margin around the path
needs the ego's rasters: that is the reach rule above. Zero links, zero bytes: both use nothing
but the ego's own data.
"""

from __future__ import annotations

import numpy as np

from cobev.classes import BevClass
from cobev.forecast.types import Forecast
from cobev.planning.costmap import D_MAX_M, sdf
from cobev.planning.extract import FootprintPlan, ScoreTable, footprint_scores

#: lambda of the caution rule: metres of assumed penetration per footprint-step of SHADOW
#: (a 1.5 m/s pedestrian over one 0.1 s planning step; module docstring).
CAUTION_LAMBDA_M = 0.15

#: How far a pedestrian hidden in SHADOW can emerge within the 1 s horizon: 1.5 m/s x 1 s.
PEDESTRIAN_REACH_M = 1.5


def caution_scores(table: ScoreTable, lam: float = CAUTION_LAMBDA_M) -> np.ndarray:
    """The cautious ego's per-candidate scores (module docstring); (N,) float64, higher = safer.

    Args:
        table: the ego's own ScoreTable (its C and f_s are used).
        lam: lambda, metres per footprint-step of SHADOW; > 0.
    """
    if not lam > 0:
        raise ValueError(f"lambda must be > 0, got {lam}")
    base = table.min_score().astype(np.float64)
    f_s = np.asarray(table.f_s, dtype=np.float64)
    return np.where(f_s > 0, np.minimum(base, -lam * f_s), base)


def reach_obstacles(M: np.ndarray, resolution_m: float, reach_m: float = PEDESTRIAN_REACH_M) -> np.ndarray:
    """The margin reading of caution: OCCUPIED, plus every cell within ``reach_m`` of a SHADOW
    cell at the same step (a pedestrian hidden anywhere in the shadow can be there within the
    horizon); (T, H, W) bool.

    Scoring the ego's candidates on the SDF of this mask (Eq. 4-6, ``min_t C``) is the margin
    version of ``ego+caution``; with no SHADOW it is ``M == OCCUPIED``.

    Args:
        M: (T, H, W) forecast classes (Eq. 3).
        resolution_m: cell size.
        reach_m: the margin, metres (default: a 1.5 m/s pedestrian over the 1 s horizon).
    """
    M = np.asarray(M)
    occ = M == BevClass.OCCUPIED
    shadow = M == BevClass.SHADOW
    if not shadow.any():
        return occ
    # Distance of each cell centre to the nearest SHADOW centre, <= reach (the SDF of Eq. 4 on
    # the shadow mask: -x inside, d - res/2 outside).
    d = sdf(shadow, resolution_m, d_max_m=reach_m + resolution_m)
    return occ | (d + 0.5 * resolution_m <= reach_m + 1e-6) | shadow


def reach_table(fc: Forecast, fp: FootprintPlan, resolution_m: float, strategy: str = "min",
                d_max_m: float = D_MAX_M, reach_m: float = PEDESTRIAN_REACH_M) -> ScoreTable:
    """The ego's candidates scored on the cautious costmap (Eq. 4-10 with
    :func:`reach_obstacles` counted as OCCUPIED); its ``min_score()`` is the margin version of
    the caution rule. Reuses the ego's forecast and footprint plan: one extra SDF, no forecast.
    """
    obst = reach_obstacles(fc.M, resolution_m, reach_m)
    m2 = np.where(obst, np.uint8(BevClass.OCCUPIED), np.asarray(fc.M, np.uint8)).astype(np.uint8)
    return footprint_scores(Forecast(fc.P, m2), sdf(obst, resolution_m, d_max_m), fp, strategy,
                            d_max_m)
