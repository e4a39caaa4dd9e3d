"""``cv``: constant-velocity extrapolation of what the agent observed (a non-learned Phi).

Built from the agent's own aligned BEV frames only (the CNN's input, ``observation_sequence``
rasters in the grid of its pose at t = 0, where the sensor stays for the forecast target).

Method, per agent:

1. **Blobs.** OCCUPIED cells of the last three input frames are split into 4-connected
   components; each has an area and a centroid (cells). OCCUPIED is the whole footprint of a
   detected agent (docs/conventions.md), so a blob is one agent or a few touching ones.
2. **Matching.** Every blob at t = 0 is paired with a blob of the previous frame within the
   speed gate (``max_speed_mps``) and of similar area (``max_area_ratio``). A pair gives a
   velocity; it is scored by how well that velocity, run backwards, lands on a blob of the
   frame before (three-frame consistency: this separates a queue of cars whose spacing is close
   to the distance they travel between frames) plus a small preference for slow motion. Pairs
   are accepted greedily by score, one to one. A blob without a partner stays where it is.
3. **Velocity.** Centroid displacement between the last two frames over their time gap, in
   cells per 0.1 s step; below ``min_speed_mps`` a blob is stationary (centroid noise).
   **Movers inside a still blob** (``split_movers``): a pedestrian touching a parked truck is
   one blob with it, and that blob hardly moves (its centroid creeps at a fraction of the
   walk). For a blob whose centroid moved less than a cell over the last gap, the cells it
   gained since the previous frame are matched, as blobs of their own (same gates), to the
   cells gained in the gap before (the walker's leading edge, which may have been a blob of its
   own then; else to the cells vacated in the last gap). A pair whose velocity, run back one more gap, lands on an OCCUPIED cell of the frame
   before (a steady walk, not a box's edge flickering between cells) becomes a blob of its own
   with that velocity, and the rest of the blob stays put.
3b. **Movers that went out of sight** (``remember_hidden``): a blob of the previous frame
   that no blob of the last frame took as its partner, that moved between the two frames
   before it, and whose cells carried on at that velocity to t = 0 lie mostly in the last
   frame's SHADOW (or inside another blob: it walked behind a truck, or into its outline) is
   kept there with that velocity. Where the carried cells are EMPTY or OUT_OF_RANGE the sensor
   sees it gone, and it is dropped. This is the pedestrian a supporter saw walking until just
   before t = 0: without it, the one agent the ego needs to hear about is forgotten.
4. **Occupancy at step k.** Every stationary blob keeps its cells; every moving blob is
   translated by ``round(k * v)`` cells (no rotation), a kept hidden mover likewise from its
   place at t = 0; cells off the grid or OUT_OF_RANGE are dropped.
5. **Visibility at step k.** OUT_OF_RANGE is the last frame's (the sensor does not move). The
   shadow is cast anew from the grid centre by the predicted occupancy: an angular depth
   buffer (``shadow_bins`` bins) holds, per direction, the nearest OCCUPIED cell's range less
   half a cell (its front face); each OCCUPIED cell covers the bins its square spans. A cell in
   range, not OCCUPIED, and farther than the depth of its direction is SHADOW; the rest of the
   range is EMPTY. So vacated cells and the cells a moving occluder uncovers become EMPTY
   (nothing hidden is invented), and its shadow travels with it.

``P`` is the one-hot of ``M`` (there is no calibrated confidence), as for the truth forecaster.
For ground-truth-vision inputs (``ego*``, no SHADOW in inputs or targets) pass
``CvConfig(cast_shadows=False)`` (``dataclasses.replace`` of a variant).

Variants (``CV_VARIANTS``): ``cv`` translates blobs (the default ``CvConfig``); ``ctrv`` also
estimates a turn rate from the heading change between the last two frame gaps and moves each
blob along an arc, turning its cells with it (constant speed and turn rate, ``turn=True``).
Cost: about 5 ms per agent on the 2-core CPU (``benchmarks/bench_forecast_cv.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import ndimage

from cobev.classes import NUM_CLASSES, BevClass
from cobev.forecast.types import Forecast

#: Frames per second of the recordings; forecast steps are one frame (0.1 s) apart.
FRAME_RATE_HZ = 10.0


@dataclass(frozen=True)
class CvConfig:
    """Parameters of the constant-velocity forecaster.

    Attributes:
        max_speed_mps: speed gate when matching blobs between frames.
        min_speed_mps: a blob slower than this is stationary.
        max_area_ratio: matched blobs differ in area (cells) by at most this factor.
        miss_cost_cells: consistency cost of a pair whose back-projection finds no blob in the
            frame before (or when there is no such frame).
        speed_cost: cost per cell of displacement between the last two frames (prefers the
            slower of two equally consistent pairs).
        turn: also estimate a constant turn rate from three frames (``ctrv``); False is
            straight constant velocity (``cv``).
        min_turn_speed_mps: a turn rate is only estimated above this speed in both gaps.
        max_turn_rate_rps: turn rates are clipped to +- this (radians per second).
        shadow_bins: angular bins of the depth buffer that casts the shadows.
        split_movers: split movers off still blobs (step 3, ``split_movers``).
        remember_hidden: keep movers that went out of sight (step 3b, ``hidden_movers``).
        min_hidden_share: share of a vanished mover's cells, carried on to t = 0, that must lie
            in SHADOW or OCCUPIED cells of the last frame for it to be kept.
        cast_shadows: cast SHADOW behind the predicted occupancy (step 5); False for
            ground-truth-vision inputs (``ego*``), whose targets hold no SHADOW: every in-range
            cell that is not OCCUPIED is then EMPTY.
    """

    max_speed_mps: float = 25.0
    min_speed_mps: float = 0.3
    max_area_ratio: float = 2.0
    miss_cost_cells: float = 4.0
    speed_cost: float = 0.05
    turn: bool = False
    min_turn_speed_mps: float = 2.0
    max_turn_rate_rps: float = 1.0
    shadow_bins: int = 2048
    split_movers: bool = True
    remember_hidden: bool = True
    min_hidden_share: float = 0.5
    cast_shadows: bool = True

    def __post_init__(self) -> None:
        if not 0 <= self.min_speed_mps < self.max_speed_mps:
            raise ValueError("CvConfig needs 0 <= min_speed_mps < max_speed_mps")
        if self.max_area_ratio < 1 or self.shadow_bins < 8:
            raise ValueError("CvConfig needs max_area_ratio >= 1 and shadow_bins >= 8")


#: The named variants: straight constant velocity, and constant speed and turn rate.
CV_VARIANTS: dict[str, CvConfig] = {"cv": CvConfig(), "ctrv": CvConfig(turn=True)}


@dataclass(frozen=True)
class Blobs:
    """Connected OCCUPIED components of one raster.

    Attributes:
        labels: (H, W) int32, 0 = background, k = blob k (1-based).
        area: (K,) float64 cells per blob.
        centroid: (K, 2) float64 (row, col) mean cell index per blob.
    """

    labels: np.ndarray
    area: np.ndarray
    centroid: np.ndarray


def find_blobs(classes: np.ndarray) -> Blobs:
    """4-connected OCCUPIED components of an (H, W) class raster."""
    return mask_blobs(classes == BevClass.OCCUPIED)


def mask_blobs(mask: np.ndarray) -> Blobs:
    """4-connected components of an (H, W) bool mask."""
    labels, k = ndimage.label(mask)
    labels = labels.astype(np.int32, copy=False)
    # Statistics over the labelled cells only (the masks are sparse).
    cells = np.flatnonzero(labels)
    flat = labels.ravel()[cells]
    rows, cols = np.divmod(cells, mask.shape[1])
    area = np.bincount(flat, minlength=k + 1)[1:].astype(np.float64)
    cr = np.bincount(flat, rows, minlength=k + 1)[1:] / np.maximum(area, 1)
    cc = np.bincount(flat, cols, minlength=k + 1)[1:] / np.maximum(area, 1)
    return Blobs(labels, area, np.stack([cr, cc], axis=1).reshape(k, 2))


@dataclass(frozen=True)
class Motion:
    """Estimated motion of the last frame's blobs.

    Attributes:
        velocity: (K, 2) float64 (row, col) cells per frame; zero for stationary or unmatched.
        turn_rate: (K,) float64 radians per frame, counter-clockwise in the drawn image
            (agent frame); zero unless a three-frame chain was found and turning is enabled.
        partner: (K,) int64 index of the matched blob of the previous frame, -1 for none.
    """

    velocity: np.ndarray
    turn_rate: np.ndarray
    partner: np.ndarray | None = None


def _heading(v: np.ndarray) -> np.ndarray:
    """Angle of (row, col) vectors in the agent frame (x = col, y = -row)."""
    return np.arctan2(-v[..., 0], v[..., 1])


def estimate_motion(
    blobs: list[Blobs], offsets: np.ndarray, resolution_m: float, cfg: CvConfig
) -> Motion:
    """Match the last frame's blobs to the previous frames' (module docstring, steps 2-3).

    Args:
        blobs: blobs of the last one, two or three frames, oldest first (last = t 0).
        offsets: their frame offsets (same length), ascending.
        resolution_m: metres per cell.
        cfg: gates and costs.
    """
    cur = blobs[-1]
    k0 = len(cur.area)
    vel, turn = np.zeros((k0, 2)), np.zeros(k0)
    partner = np.full(k0, -1, np.int64)
    if len(blobs) < 2 or not k0 or not len(blobs[-2].area):
        return Motion(vel, turn, partner)
    prev = blobs[-2]
    dt1 = float(offsets[-1] - offsets[-2])
    gate = cfg.max_speed_mps * dt1 / FRAME_RATE_HZ / resolution_m
    d = cur.centroid[:, None, :] - prev.centroid[None, :, :]  # Shape: (K0, K1, 2)
    dist = np.hypot(d[..., 0], d[..., 1])
    ratio = cur.area[:, None] / prev.area[None, :]
    ok = (dist <= gate) & (ratio <= cfg.max_area_ratio) & (ratio >= 1 / cfg.max_area_ratio)
    resid = np.full(dist.shape, np.inf)
    older_idx = np.zeros(dist.shape, np.int64)
    three = len(blobs) >= 3 and len(blobs[-3].area) > 0
    if three:
        older = blobs[-3]
        dt2 = float(offsets[-2] - offsets[-3])
        back = prev.centroid[None, :, :] - d * (dt2 / dt1)  # Shape: (K0, K1, 2)
        e = back[:, :, None, :] - older.centroid[None, None, :, :]  # Shape: (K0, K1, K2, 2)
        e = np.hypot(e[..., 0], e[..., 1])
        older_idx, resid = e.argmin(axis=2), e.min(axis=2)
    chained = resid < cfg.miss_cost_cells
    cost = np.where(chained, resid, cfg.miss_cost_cells) + cfg.speed_cost * dist
    cost[~ok] = np.inf
    taken0, taken1 = np.zeros(k0, bool), np.zeros(cost.shape[1], bool)
    min_turn = cfg.min_turn_speed_mps / FRAME_RATE_HZ / resolution_m
    max_turn = cfg.max_turn_rate_rps / FRAME_RATE_HZ
    for flat in np.argsort(cost, axis=None, kind="stable"):
        i, j = divmod(int(flat), cost.shape[1])
        if not np.isfinite(cost[i, j]):
            break
        if taken0[i] or taken1[j]:
            continue
        taken0[i] = taken1[j] = True
        partner[i] = j
        vel[i] = d[i, j] / dt1
        if cfg.turn and three and chained[i, j]:
            v_old = (prev.centroid[j] - blobs[-3].centroid[older_idx[i, j]]) / dt2
            if min(np.hypot(*vel[i]), np.hypot(*v_old)) >= min_turn:
                dh = (_heading(vel[i]) - _heading(v_old) + np.pi) % (2 * np.pi) - np.pi
                turn[i] = np.clip(dh / (0.5 * (dt1 + dt2)), -max_turn, max_turn)
    min_cells = cfg.min_speed_mps / FRAME_RATE_HZ / resolution_m
    still = np.hypot(vel[:, 0], vel[:, 1]) < min_cells
    vel[still], turn[still] = 0.0, 0.0
    return Motion(vel, turn, partner)


def split_movers(
    frames: list[np.ndarray], blobs: list[Blobs], motion: Motion, offsets: np.ndarray,
    resolution_m: float, cfg: CvConfig,
) -> tuple[Blobs, Motion]:
    """Movers inside a still blob (module docstring, step 3): the last frame's blobs and motion
    with each such mover split off as a blob of its own (appended after the others).

    Args:
        frames: the (H, W) class rasters the blobs came from, oldest first (two or three).
        blobs, motion: their blobs and the last frame's motion (``estimate_motion``).
        offsets: the frames' offsets, ascending.
    """
    cur = blobs[-1]
    if len(frames) < 3 or motion.partner is None or not len(cur.area):
        return cur, motion
    occ = [f == BevClass.OCCUPIED for f in frames]
    dt1, dt2 = float(offsets[-1] - offsets[-2]), float(offsets[-2] - offsets[-3])
    # Blobs whose centroid moved less than a cell over the gap, and that gained cells since
    # the previous frame, can hold a mover.
    slow = (motion.partner >= 0) & (np.hypot(*motion.velocity.T) * dt1 < 1.0)
    grew = np.zeros(len(slow), bool)
    grew[cur.labels[occ[-1] & ~occ[-2]] - 1] = True
    labels = cur.labels.copy()
    area, centroid = [cur.area], [cur.centroid]
    vel, turn = [motion.velocity.copy()], [motion.turn_rate.copy()]
    k = len(cur.area)
    h, w = labels.shape
    # The leading edge a walk gains in each gap moves with the walker: the cells gained now
    # are matched to those gained in the gap before (anywhere: the walker may have been a blob
    # of its own then). Where there are none, the cells lost in the last gap stand in (their
    # spacing to the gained ones is up to a body longer).
    edge = mask_blobs(occ[-2] & ~occ[-3])
    lost = mask_blobs(occ[-2] & ~occ[-1])
    for i in np.flatnonzero(slow & grew):
        g = mask_blobs((cur.labels == i + 1) & ~occ[-2])
        sub = estimate_motion([edge, g], offsets[-2:], resolution_m, cfg)
        by_edge = np.any(sub.velocity != 0)
        if not by_edge:
            sub = estimate_motion([lost, g], offsets[-2:], resolution_m, cfg)
        for a in np.flatnonzero(np.any(sub.velocity != 0, axis=1)):
            back = g.centroid[a] - sub.velocity[a] * (dt1 + dt2)  # where it was two frames ago
            r, c = np.rint(back).astype(np.int64)
            r0, r1, c0, c1 = max(r - 1, 0), min(r + 2, h), max(c - 1, 0), min(c + 2, w)
            if r0 >= r1 or c0 >= c1 or not occ[-3][r0:r1, c0:c1].any():
                continue  # no steady walk behind it: a box edge flickering, not a mover
            # Its body: the cells gained now, and those gained the gap before that it still
            # covers (a walker slower than its own length per gap).
            body = g.labels == a + 1
            if by_edge:
                body |= (edge.labels == sub.partner[a] + 1) & (cur.labels == i + 1)
            k += 1
            labels[body] = k
            rows, cols = np.nonzero(body)
            area.append(np.array([float(rows.size)]))
            centroid.append(np.array([[rows.mean(), cols.mean()]]))
            vel.append(sub.velocity[a : a + 1])
            turn.append(np.zeros(1))
            vel[0][i], turn[0][i] = 0.0, 0.0  # its creep was the mover's: the rest stays put
    if k == len(cur.area):
        return cur, motion
    partner = np.concatenate([motion.partner, np.full(k - len(cur.area), -1, np.int64)])
    return (Blobs(labels, np.concatenate(area), np.concatenate(centroid)),
            Motion(np.concatenate(vel), np.concatenate(turn), partner))


def hidden_movers(last: np.ndarray, blobs: list[Blobs], motion: Motion, offsets: np.ndarray,
                  resolution_m: float, cfg: CvConfig) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Movers of the previous frame that went out of sight (module docstring, step 3b).

    A blob of the previous frame that no blob of the last frame took as its partner, that moved
    since the frame before (its velocity from matching those two frames), and whose cells,
    carried on to t = 0, lie mostly (``min_hidden_share``) in the last frame's SHADOW or
    OCCUPIED cells (hidden behind or merged into another agent; not seen to be gone: EMPTY or
    OUT_OF_RANGE) is kept, at that place and with that velocity.

    Args:
        last: (H, W) classes of the last frame.
        blobs: blobs of the last three frames, oldest first.
        motion: the last frame's motion (``estimate_motion``; its ``partner`` says which
            blobs of the previous frame were taken).
        offsets: the three frames' offsets, ascending.
        resolution_m, cfg: as for ``estimate_motion``.

    Returns:
        One (rows, cols, velocity) per such mover: float64 cell positions at t = 0 and (2,)
        cells per frame.
    """
    if len(blobs) < 3 or motion.partner is None or not len(blobs[-2].area):
        return []
    prev = blobs[-2]
    dt1 = float(offsets[-1] - offsets[-2])
    before = estimate_motion(blobs[:2], offsets[:2], resolution_m, cfg)
    taken = np.zeros(len(prev.area), bool)
    taken[motion.partner[motion.partner >= 0]] = True
    h, w = last.shape
    out = []
    for j in np.flatnonzero(~taken & np.any(before.velocity != 0, axis=1)):
        rows, cols = np.nonzero(prev.labels == j + 1)
        v = before.velocity[j]
        r0, c0 = rows + v[0] * dt1, cols + v[1] * dt1
        ri, ci = np.rint(r0).astype(np.int64), np.rint(c0).astype(np.int64)
        inside = (ri >= 0) & (ri < h) & (ci >= 0) & (ci < w)
        if not inside.any():
            continue
        cls = last[ri[inside], ci[inside]]
        hidden = (cls == BevClass.SHADOW) | (cls == BevClass.OCCUPIED)
        if hidden.sum() >= cfg.min_hidden_share * rows.size:
            out.append((r0, c0, v))
    return out


def blob_paths(motion: Motion, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, K, 2) centroid displacement (cells) and (T, K) heading change at steps 1..T.

    Constant speed and turn rate: step s moves by the velocity turned by ``turn * (s - 1/2)``
    (midpoint rule); with ``turn = 0`` this is ``k * velocity``.
    """
    v, w = motion.velocity, motion.turn_rate
    s = np.arange(1, horizon + 1, dtype=np.float64)[:, None]  # Shape: (T, 1)
    ang = w[None, :] * (s - 0.5)  # Shape: (T, K) counter-clockwise in the agent frame
    ca, sa = np.cos(ang), np.sin(ang)
    # Rotating (x, y) = (col, -row) counter-clockwise, written in (row, col).
    step_r = ca * v[None, :, 0] - sa * v[None, :, 1]
    step_c = sa * v[None, :, 0] + ca * v[None, :, 1]
    disp = np.cumsum(np.stack([step_r, step_c], axis=-1), axis=0)
    return disp, w[None, :] * s


@lru_cache(maxsize=8)
def _polar(shape: tuple[int, int], bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-cell (range in cells, centre bin, first bin spanned, number of bins spanned),
    seen from the grid centre; read-only."""
    h, w = shape
    r, c = np.mgrid[0:h, 0:w].astype(np.float64)
    y, x = (r + 0.5 - h / 2), (c + 0.5 - w / 2)
    rng = np.hypot(x, y)
    ang = np.arctan2(y, x)
    scale = bins / (2 * np.pi)
    centre_bin = np.floor((ang % (2 * np.pi)) * scale).astype(np.int64) % bins
    corners = [np.arctan2(y + dy, x + dx) for dy in (-0.5, 0.5) for dx in (-0.5, 0.5)]
    rel = np.stack([(a - ang + np.pi) % (2 * np.pi) - np.pi for a in corners])
    lo = np.floor((ang + rel.min(0)) * scale).astype(np.int64)
    n = np.floor((ang + rel.max(0)) * scale).astype(np.int64) - lo + 1
    n[rng < 1.0] = 0  # a cell at the sensor spans every direction: it casts no shadow
    out = (rng, centre_bin, lo % bins, np.minimum(n, bins))
    for a in out:
        a.flags.writeable = False
    return out


def cast_classes(occupied: np.ndarray, out_of_range: np.ndarray, bins: int,
                 shadows: bool = True) -> np.ndarray:
    """(H, W) uint8 classes seen from the grid centre for a predicted OCCUPIED mask (step 5);
    without ``shadows`` nothing is SHADOW (ground-truth vision)."""
    rng, centre_bin, lo, n = _polar(occupied.shape, int(bins))
    occ = occupied & ~out_of_range
    depth = np.full(bins, np.inf)
    idx = np.flatnonzero(occ) if shadows else np.zeros(0, np.int64)
    if idx.size:
        cnt = n.ravel()[idx]
        rep = np.repeat(idx, cnt)
        start = np.repeat(np.cumsum(cnt) - cnt, cnt)
        b = (lo.ravel()[rep] + np.arange(rep.size) - start) % bins
        np.minimum.at(depth, b, rng.ravel()[rep] - 0.5)
    shadow = (rng > depth[centre_bin]) & ~occ & ~out_of_range
    out = np.full(occupied.shape, np.uint8(BevClass.EMPTY))
    out[shadow] = BevClass.SHADOW
    out[occ] = BevClass.OCCUPIED
    out[out_of_range] = BevClass.OUT_OF_RANGE
    return out


def cv_masks(
    frames: np.ndarray, frame_offsets: np.ndarray, horizon: int, resolution_m: float,
    cfg: CvConfig = CvConfig(),
) -> np.ndarray:
    """(T, H, W) uint8 constant-velocity forecast of one agent's (F, H, W) aligned frames."""
    frames = np.asarray(frames)
    offsets = np.asarray(frame_offsets, dtype=np.float64)
    used = list(range(max(0, len(frames) - 3), len(frames)))
    blobs = [find_blobs(frames[i]) for i in used]
    motion = estimate_motion(blobs, offsets[used], resolution_m, cfg)
    if cfg.split_movers:
        cur, motion = split_movers([frames[i] for i in used], blobs, motion, offsets[used],
                                   resolution_m, cfg)
    else:
        cur = blobs[-1]
    last = frames[-1]
    h, w = last.shape
    ghosts = (hidden_movers(last, blobs, motion, offsets[used], resolution_m, cfg)
              if cfg.remember_hidden else [])
    oor = last == BevClass.OUT_OF_RANGE
    lab = cur.labels
    is_moving = np.concatenate([[False], np.any(motion.velocity != 0, axis=1)])
    cells = is_moving[lab]
    static = (lab > 0) & ~cells
    rr, cc = np.nonzero(cells)
    blob = lab[rr, cc] - 1
    dr, dc = rr - cur.centroid[blob, 0], cc - cur.centroid[blob, 1]
    disp, theta = blob_paths(motion, horizon)
    out = np.empty((horizon, h, w), np.uint8)
    for k in range(horizon):
        occ = static.copy()
        if rr.size:
            ca, sa = np.cos(theta[k, blob]), np.sin(theta[k, blob])
            r2 = np.rint(cur.centroid[blob, 0] + ca * dr - sa * dc + disp[k, blob, 0])
            c2 = np.rint(cur.centroid[blob, 1] + sa * dr + ca * dc + disp[k, blob, 1])
            keep = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
            occ[r2[keep].astype(np.int64), c2[keep].astype(np.int64)] = True
        for gr, gc, gv in ghosts:
            r2, c2 = np.rint(gr + (k + 1) * gv[0]), np.rint(gc + (k + 1) * gv[1])
            keep = (r2 >= 0) & (r2 < h) & (c2 >= 0) & (c2 < w)
            occ[r2[keep].astype(np.int64), c2[keep].astype(np.int64)] = True
        out[k] = cast_classes(occ, oor, cfg.shadow_bins, cfg.cast_shadows)
    return out


def one_hot_forecast(masks: np.ndarray) -> Forecast:
    """A Forecast whose P is the one-hot of (T, H, W) uint8 masks."""
    P = np.empty((masks.shape[0], NUM_CLASSES) + masks.shape[1:], np.float32)
    for c in range(NUM_CLASSES):
        np.equal(masks, c, out=P[:, c], casting="unsafe")
    return Forecast(P, masks)


def cv_forecast(
    obs: np.ndarray, frame_offsets: np.ndarray, horizon: int, resolution_m: float,
    cfg: CvConfig = CvConfig(),
) -> list[Forecast]:
    """Constant-velocity forecasts (module docstring) for a batch of agents.

    Args:
        obs: (B, F, H, W) uint8 BevClass rasters aligned in each agent's t = 0 grid, oldest
            first (exactly the CNN input, ``ForecastConfig.obs_indices``).
        frame_offsets: (F,) frame of each input relative to t = 0, ascending, ending at 0
            (e.g. -20, -15, -10, -5, 0 at 10 Hz).
        horizon: number of future steps, t = 1..horizon (0.1 s each).
        resolution_m: metres per cell.
        cfg: matching gates and shadow buffer.

    Returns:
        One Forecast per batch row: P (T, 4, H, W) float32 one-hot, M (T, H, W) uint8.
    """
    obs = np.asarray(obs)
    offsets = np.asarray(frame_offsets)
    if obs.ndim != 4 or obs.dtype != np.uint8:
        raise ValueError(f"obs must be (B, F, H, W) uint8, got {obs.shape} {obs.dtype}")
    if offsets.shape != (obs.shape[1],):
        raise ValueError(f"frame_offsets {offsets.shape} must be ({obs.shape[1]},)")
    if np.any(np.diff(offsets) <= 0) or offsets[-1] != 0:
        raise ValueError(f"frame_offsets must ascend and end at 0, got {offsets.tolist()}")
    if horizon < 1 or resolution_m <= 0:
        raise ValueError("horizon must be >= 1 and resolution_m > 0")
    return [one_hot_forecast(cv_masks(o, offsets, horizon, resolution_m, cfg)) for o in obs]
