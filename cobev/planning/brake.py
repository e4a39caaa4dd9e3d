"""Safety first among near-equal candidates: the ``+brake`` rows of Table 1 (not in the paper).

Eq. (17) ranks by the fused score alone. Scores are clearances on a 0.5 m grid, so two
candidates a few centimetres apart in score are not told apart by the forecast at all; on the
twins, the candidate that passes the hidden pedestrian and the one that hits it often score
within 0.1 m of each other (docs/results.md, "A brake band"). The ``+brake`` rule keeps the
ranking but, among the candidates whose score lies within ``BRAKE_BAND_M`` of the best, puts
the shortest path first (the hardest braking), then the higher score, then the tie order:

    band = {i : F_i >= max_j F_j - delta},   rank band by (path length asc, F_i desc),
    then every other candidate by F_i desc.

``delta`` = 0.1 m, a fifth of a grid cell, was fixed on the built-in synthetic root (it is the
smallest of 0, 1e-6, 0.02, 0.1 m that removed its near-miss collisions) before any real
location was scored. The rule needs nothing but the ego's own candidates, so ``ego+brake`` is a
single-agent control: a collaborative gain counts only beyond it (DESIGN section 4).
"""

from __future__ import annotations

import numpy as np

from cobev.planning.fusion import prioritize

#: Candidates scoring within this many metres of the best count as equal (a fifth of a cell).
BRAKE_BAND_M = 0.1


def path_lengths(candidates: np.ndarray) -> np.ndarray:
    """(N,) metres: each candidate's path from the ego's t = 0 pose (the origin of its frame)
    through its T poses (``candidates`` (N, T, 3) in the ego frame)."""
    c = np.asarray(candidates, dtype=np.float64)
    if c.ndim != 3 or c.shape[2] < 2:
        raise ValueError(f"candidates must be (N, T, 3) poses, got shape {c.shape}")
    xy = np.concatenate([np.zeros((c.shape[0], 1, 2)), c[:, :, :2]], axis=1)
    return np.hypot(*np.diff(xy, axis=1).transpose(2, 0, 1)).sum(axis=1)


def safety_first(scores: np.ndarray, candidates: np.ndarray, tie_order: np.ndarray,
                 band_m: float = BRAKE_BAND_M) -> tuple[np.ndarray, np.ndarray]:
    """(ranking (N,), scores (N,)) of the ``+brake`` rule (module docstring).

    The returned scores order the candidates exactly as the ranking does (higher first) and
    are equal only where the rule cannot tell two candidates apart (same path length and same
    score inside the band, same score outside it), so Table 1's expected ties average over
    exactly those.
    """
    s = np.asarray(scores, dtype=np.float64)
    n = len(s)
    if n == 0:
        return np.zeros(0, np.int64), s
    length = path_lengths(candidates)
    if length.shape != (n,):
        raise ValueError(f"{n} scores but {length.shape[0]} candidates")
    best = float(s.max())
    band = s >= best - float(band_m)
    out = s.copy()
    idx = np.flatnonzero(band)
    # Groups inside the band, best first: shorter path, then higher score (rounded to the
    # float32 the tables carry, so float noise makes no order).
    len_key = np.round(length[idx], 6)
    s_key = np.round(s[idx], 6)
    pairs = sorted(set(zip(len_key.tolist(), (-s_key).tolist(), strict=True)))
    rank = {p: g for g, p in enumerate(pairs)}
    groups = np.array([rank[(a, -b)] for a, b in zip(len_key.tolist(), s_key.tolist(),
                                                       strict=True)])
    out[idx] = best + 1.0 + (len(pairs) - 1 - groups)
    return prioritize(out, tie_order).astype(np.int64), out
