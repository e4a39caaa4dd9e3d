"""Colours, sizes and array helpers of the scene layers (drawing style only, no viser calls).

World coordinates never reach these helpers' callers unshifted (``Layers.local``); everything
here works on plain numpy arrays so it can be tested without a server.
"""

from __future__ import annotations

import cv2
import numpy as np

from cobev.geometry import box_corners

#: Layer names, in the order the panel lists their toggles.
LAYERS = (
    "map",
    "agents",
    "labels",
    "rays",
    "shadow",
    "forecast",
    "sdf",
    "candidates",
    "plan",
    "compare",
    "links",
)

#: Layers hidden until the user switches them on (they cover the others; ``compare``: the
#: compare view, a second mode's chosen plan). ``plan`` is the chosen plan of the mode on
#: screen, apart from the other candidates: hiding the candidates keeps it.
DEFAULT_HIDDEN = ("sdf", "forecast", "compare")

#: RGB colours of agent roles.
ROLE_COLORS = {
    "ego": (220, 40, 40),
    "comm": (40, 110, 230),
    "idle": (150, 175, 205),  # communication-capable but switched off
    "other": (165, 165, 165),
    "pedestrian": (245, 150, 30),
    "added": (60, 60, 60),  # occluders / pedestrians the user (or the generator) inserted
}
UNSEEN_COLOR = (230, 0, 200)
#: The ego's recorded box in the planning window ("what the driver did"), washed out.
RECORDED_EGO_COLOR = (240, 190, 190)
#: Per-communicator colours (paper Fig. 3: blue, purple, yellow).
COMM_PALETTE = ((40, 110, 230), (150, 60, 200), (215, 170, 0), (30, 170, 180), (120, 80, 40))
#: The chosen candidate and the outline of the top-10.
CHOSEN_COLOR = (0, 90, 255)
TOPK_COLOR = (25, 25, 25)
COLLIDE_COLOR = (200, 0, 0)
#: The compare view's second plan (orange, outlined dark): apart from the blue chosen plan,
#: the score ramp's red-amber-green and the magenta of the never-seen agents.
COMPARE_COLOR = (255, 120, 0)
#: Shadow (occluded, in range) of the ego, and the alpha of a supporter's shadow (its colour).
SHADOW_EGO_RGBA = (90, 90, 110, 45)
SHADOW_ALPHA = 22
#: Forecast OCCUPIED cells (a forecast's SHADOW cells take the agent's colour, alpha 50).
FORECAST_OCCUPIED_RGBA = (200, 30, 30, 170)
FORECAST_SHADOW_ALPHA = 50
#: Alpha of the SDF costmap raster.
SDF_ALPHA = 110
#: Candidate-score ramp by rank: worst, middle, best.
SCORE_RAMP = ((215, 35, 35), (240, 170, 30), (30, 160, 60))


def sdf_range(d_max_m: float) -> tuple[float, float]:
    """(low, high) metres of the SDF colour scale (red at low, green at high)."""
    return (-d_max_m / 4, d_max_m)

#: Lines are drawn this many pixels wide per metre of their nominal thickness (viser's
#: "screen" units: a fixed pixel width, about the world width at the ego framing of a
#: 1400 x 900 canvas). A world-unit line costs the browser a second, transparent draw of every
#: segment for its anti-aliased fringe; under software WebGL each draw call is what a frame
#: costs (docs: benchmarks/results/browser.md).
LINE_PX_PER_M = 16.0
#: Map way types at least this thick share the "borders" node, the others "markings".
MAP_BORDER_M = 0.15

#: Map way type -> (colour, thickness m).
LANE_STYLE = {
    "curbstone": ((70, 70, 70), 0.25),
    "road_border": ((70, 70, 70), 0.25),
    "guard_rail": ((70, 70, 70), 0.25),
    "line_thick": ((120, 120, 120), 0.18),
    "line_thin": ((150, 150, 150), 0.1),
    "virtual": ((205, 215, 235), 0.05),
    "stop_line": ((200, 80, 80), 0.2),
    "pedestrian_marking": ((220, 190, 60), 0.15),
}
DEFAULT_LANE = ((180, 180, 180), 0.08)

#: Height of each layer above the ground (later = on top).
Z = {
    "map": 0.0,
    "sdf": -0.06,
    "forecast": -0.04,
    "shadow": -0.02,
    "rays": 0.02,
    "agents": 0.0,
    "candidates": 0.4,
    "plan": 0.52,  # the chosen plan: above the top-10 (0.48) and the compare view, below the X's
    "compare": 0.49,  # above the top-10 (0.48), below the chosen plan (0.52) and the X's
    "links": 0.6,
    "labels": 1.0,
}
#: Boxes are flat slabs: the view is top-down, a tall box only hides its neighbours.
BOX_HEIGHT_M = 0.3


def fade(rgb, amount: float, to=(255, 255, 255)) -> tuple[int, int, int]:
    """``rgb`` mixed with ``to`` (``amount`` 0 = unchanged, 1 = ``to``)."""
    return tuple(int(round((1 - amount) * c + amount * t)) for c, t in zip(rgb, to, strict=True))


def yaw_wxyz(yaw: np.ndarray | float) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``yaw`` about +z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], -1)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(P, 2) polyline -> (P-1, 2, 2) segments."""
    return np.stack([points[:-1], points[1:]], axis=1)


def simplify_polyline(points: np.ndarray, tol_m: float) -> np.ndarray:
    """Douglas-Peucker: the vertices of a (P, 2) polyline that keep every dropped vertex within
    ``tol_m`` of the simplified line (the ends always kept)."""
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) <= 2 or tol_m <= 0:
        return pts
    keep = np.zeros(len(pts), bool)
    keep[[0, -1]] = True
    stack = [(0, len(pts) - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = pts[i], pts[j]
        ab = b - a
        L = float(np.hypot(*ab))
        mid = pts[i + 1 : j] - a
        if L < 1e-12:
            d = np.hypot(mid[:, 0], mid[:, 1])
        else:
            d = np.abs(ab[0] * mid[:, 1] - ab[1] * mid[:, 0]) / L
        k = int(np.argmax(d))
        if d[k] > tol_m:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return pts[keep]


def lift(segments: np.ndarray, z: float) -> np.ndarray:
    """(N, 2, 2) planar segments -> (N, 2, 3) at height ``z``."""
    out = np.empty(segments.shape[:-1] + (3,), dtype=np.float32)
    out[..., :2] = segments
    out[..., 2] = z
    return out


def close(a, b, atol: float) -> bool:
    """Whether two short vectors (a pose, a position) agree within ``atol`` everywhere: the
    redraw compares a few dozen of them per frame, and ``np.allclose`` costs ~50x as much."""
    return all(abs(float(x) - float(y)) <= atol for x, y in zip(a, b, strict=True))


def box_outline_segments(xy, yaw, length, width) -> np.ndarray:
    """(K, 5, 2, 2) outline (4 edges + heading tick) of K oriented boxes."""
    corners = box_corners(xy, yaw, length, width)  # Shape: (K, 4, 2)
    edges = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2)  # Shape: (K, 4, 2, 2)
    nose = 0.5 * (corners[:, 0] + corners[:, 1])
    tick = np.stack([np.asarray(xy, dtype=np.float64), nose], axis=1)[:, None]
    return np.concatenate([edges, tick], axis=1)


def cross_segments(xy: np.ndarray, half: float = 0.6) -> np.ndarray:
    """(2K, 2, 2) an X of half-size ``half`` at each of K points."""
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    a = np.stack([xy + [-half, -half], xy + [half, half]], 1)
    b = np.stack([xy + [-half, half], xy + [half, -half]], 1)
    return np.concatenate([a, b]) if len(xy) else np.zeros((0, 2, 2))


def class_rgba(classes: np.ndarray, colors: dict[int, tuple[int, int, int, int]]) -> np.ndarray:
    """(H, W) class raster -> (H, W, 4) uint8 RGBA using a class -> colour table."""
    lut = np.zeros((256, 4), dtype=np.uint8)
    for cls, rgba in colors.items():
        lut[int(cls)] = rgba
    return lut[classes]


#: A composite raster is at most this many pixels on a side (coarser cells beyond).
COMPOSITE_MAX_PX = 1024
#: Colours a raster's palette is collected for one at a time (``palette_indices``); beyond,
#: a sort finds them.
PALETTE_SCAN_MAX = 16


def palette_indices(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The distinct colours of an RGBA raster's visible pixels, and each pixel's among them.

    Args:
        img: (H, W, 4) uint8.

    Returns:
        (palette, index): (P,) the RGBA colours whose alpha is not 0, as uint32 words (the
        four bytes in memory order), first-seen order; (H, W) int index image, 0 where the
        pixel is fully transparent, j + 1 where it is ``palette[j]``.
    """
    flat = np.ascontiguousarray(img, dtype=np.uint8).reshape(-1).view(np.uint32)
    rest = np.flatnonzero(img[..., 3].reshape(-1))
    index = np.zeros(flat.shape, np.int32)
    palette: list[int] = []
    # A shadow or forecast raster holds a handful of colours: peel them off one at a time
    # (linear passes), and sort only what is left after PALETTE_SCAN_MAX of them.
    while len(rest) and len(palette) < PALETTE_SCAN_MAX:
        c = flat[rest[0]]
        same = flat[rest] == c
        index[rest[same]] = len(palette) + 1
        palette.append(int(c))
        rest = rest[~same]
    pal = np.array(palette, np.uint32)
    if len(rest):
        more, inv = np.unique(flat[rest], return_inverse=True)
        index[rest] = len(pal) + 1 + inv.reshape(-1)
        pal = np.concatenate([pal, more.astype(np.uint32)])
    return pal, index.reshape(img.shape[:2])


def _over(colors: np.ndarray) -> np.ndarray:
    """(K, 4) uint8 RGBA stacked bottom to top -> (4,) float32 (rgb, alpha) of "over", rgb not
    premultiplied (alpha 0: all zeros)."""
    acc = np.zeros(4, np.float32)
    for pix in colors.astype(np.float32):
        a = pix[3:4] / 255.0
        acc[:3] = pix[:3] * a + acc[:3] * (1 - a)
        acc[3:] = a + acc[3:] * (1 - a)
    if acc[3] > 0:
        acc[:3] /= acc[3:]
    acc[3] *= 255.0
    return acc


def composite_rgba(
    images: list[np.ndarray],
    poses: list[np.ndarray],
    size_m: tuple[float, float],
    res_m: float | None = None,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Several agent-centred RGBA rasters as one north-up image ("over", later on top),
    cropped to the cells that are not fully transparent: one node for the browser to fill
    instead of one per raster (overlaps filled once).

    Each output cell takes, from every raster, the pixel under the cell's centre (nearest, no
    interpolation), and blends them "over" in float32.

    Args:
        images: (H, W, 4) uint8 each, row 0 = the agent's +y (docs/conventions.md).
        poses: (3,) world pose of each raster's centre (x, y, heading).
        size_m: (height, width) of each raster in metres.
        res_m: the composite's cell size (default: the rasters' finest pixel); a cell finer
            than the rasters' keeps a rotated raster's edges from stair-stepping at its own
            pixel size.

    Returns:
        (image, (x0, y0, x1, y1)): the (h, w, 4) image, row 0 = north, and its world
        bounds; None when every pixel is transparent.
    """
    # On the time-step path. A shadow or forecast raster has a few colours: each raster
    # becomes a palette and an index image (``palette_indices``), the index images are
    # resampled (OpenCV, nearest) and combined into one code per cell (mixed radix), and
    # "over" is worked out once per code that occurs, not once per cell.
    boxes, layers = [], []
    for img, pose in zip(images, poses, strict=True):
        palette, index = palette_indices(img)
        if not len(palette):
            continue
        opaque = index != 0
        row_any, col_any = opaque.any(axis=1), opaque.any(axis=0)
        h, w = img.shape[:2]
        r0, r1 = int(np.argmax(row_any)), h - 1 - int(np.argmax(row_any[::-1]))
        c0, c1 = int(np.argmax(col_any)), w - 1 - int(np.argmax(col_any[::-1]))
        px, py = size_m[1] / w, size_m[0] / h  # metres per pixel along agent x, y
        # Corners of the opaque pixels' box in the agent frame, then in the world.
        lx = (np.array([c0, c1 + 1]) - w / 2) * px
        ly = (h / 2 - np.array([r1 + 1, r0])) * py
        c, sn = np.cos(pose[2]), np.sin(pose[2])
        gx, gy = np.meshgrid(lx, ly)
        boxes.append(np.stack([pose[0] + c * gx - sn * gy, pose[1] + sn * gx + c * gy], -1))
        layers.append((palette, index, pose, px, py))
    if not boxes:
        return None
    pts = np.concatenate([b.reshape(-1, 2) for b in boxes])
    res = min(size_m[1] / images[0].shape[1], size_m[0] / images[0].shape[0])
    res = float(res_m) if res_m is not None else res
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    res = max(res, float(np.max(hi - lo)) / COMPOSITE_MAX_PX)
    n = np.maximum(np.ceil((hi - lo) / res).astype(int), 1)  # (nx, ny)
    hi = lo + n * res
    nx, ny = int(n[0]), int(n[1])
    code = np.zeros((ny, nx), np.int64)
    radix = 1
    for palette, index, pose, px, py in layers:
        h, w = index.shape
        c, sn = np.cos(pose[2]), np.sin(pose[2])
        # Cell (i, j) centre: x = x0 + (j + 1/2) res, y = y1 - (i + 1/2) res; in the raster,
        # column u = (c dx + sn dy) / px + w / 2 and row v = h / 2 - (-sn dx + c dy) / py,
        # (dx, dy) from the raster's centre. OpenCV's nearest rounds: -1/2 makes it a floor.
        dx0 = lo[0] + 0.5 * res - pose[0]
        dy0 = hi[1] - 0.5 * res - pose[1]
        m = np.array([
            [c * res / px, -sn * res / px, (c * dx0 + sn * dy0) / px + w / 2 - 0.5],
            [sn * res / py, c * res / py, h / 2 - (c * dy0 - sn * dx0) / py - 0.5],
        ])
        src = index.astype(np.uint8 if len(palette) < 256 else np.float32)
        sampled = cv2.warpAffine(
            src, m, (nx, ny), flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT, borderValue=0,
        )
        code += sampled.astype(np.int64) * radix
        radix *= len(palette) + 1
    codes, cells = np.unique(code, return_inverse=True) if radix > 1 << 16 else (None, code)
    present = codes if codes is not None else np.flatnonzero(np.bincount(code.ravel()))
    lut = np.zeros((len(present) if codes is not None else radix, 4), np.uint8)
    for j, k in enumerate(present):
        stack, r = [], 1
        for palette, *_ in layers:
            i = (int(k) // r) % (len(palette) + 1)
            if i:
                stack.append(palette[i - 1 : i].view(np.uint8))
            r *= len(palette) + 1
        if stack:
            lut[j if codes is not None else k] = np.round(_over(np.stack(stack))).clip(0, 255)
    image = lut.take(cells.reshape(ny, nx), axis=0)
    return image, np.array([lo[0], lo[1], hi[0], hi[1]])


def scalar_rgba(values: np.ndarray, vmin: float, vmax: float, alpha: int = 150) -> np.ndarray:
    """(H, W) scalar field -> (H, W, 4) uint8 RGBA, red (low) to green (high)."""
    s = np.clip((np.asarray(values, dtype=np.float32) - vmin) / max(vmax - vmin, 1e-9), 0, 1)
    out = np.empty(s.shape + (4,), dtype=np.uint8)
    out[..., 0] = (255 * (1 - s)).astype(np.uint8)
    out[..., 1] = (200 * s).astype(np.uint8)
    out[..., 2] = 60
    out[..., 3] = alpha
    return out


def score_colors(scores: np.ndarray) -> np.ndarray:
    """(N,) scores -> (N, 3) uint8 by rank: red for the lowest (most dangerous) through orange
    to green for the highest (ranks, not values: a few huge scores must not wash out the rest)."""
    scores = np.asarray(scores, dtype=np.float64)
    finite = np.isfinite(scores)
    if not finite.any():
        return np.tile(np.array([[120, 120, 120]], np.uint8), (len(scores), 1))
    ranks = np.argsort(np.argsort(np.where(finite, scores, -np.inf), kind="stable"), kind="stable")
    s = ranks / max(len(scores) - 1, 1)
    red, amber, green = (np.array(c) for c in SCORE_RAMP)
    lo = (s < 0.5)[:, None]
    u = np.where(s < 0.5, 2 * s, 2 * s - 1)[:, None]
    out = np.where(lo, red + u * (amber - red), amber + u * (green - amber))
    return out.astype(np.uint8)


CUBE_V = np.array(
    [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (0.0, 1.0)], dtype=np.float32
)
CUBE_F = np.array(
    [
        [0, 2, 1],
        [1, 2, 3],
        [4, 5, 6],
        [5, 7, 6],
        [0, 1, 4],
        [1, 5, 4],
        [2, 6, 3],
        [3, 6, 7],
        [0, 4, 2],
        [2, 4, 6],
        [1, 3, 5],
        [3, 7, 5],
    ],
    dtype=np.uint32,
)


# ------------------------------------------------------------------ label layout
#: viser's labels are drawn at a fixed size on screen: a 12 CSS px em at ``font_screen_scale``
#: 1 (viser's ``LabelRenderer``), whatever the zoom; the dashboard's at :data:`LABEL_SCALE`.
LABEL_SCALE = 0.8
LABEL_EM_PX = 12.0 * LABEL_SCALE
#: Advance widths in em, at most, of the label font (viser's stack, in Debian's Chromium the
#: metrics of Arial: measured with ``measureText``, ``tests/test_browser_features.py``):
#: narrow punctuation and letters, capitals, the widest glyphs; everything else
#: (lower case, digits) at most ``_EM_DEFAULT``.
_NARROW = frozenset(" !\"'()*,-./:;[\\]`{|}fijlrtI\u00b7")
_WIDE = frozenset("@%WMmw\u2715")
_EM_NARROW, _EM_DEFAULT, _EM_UPPER, _EM_WIDE = 0.34, 0.56, 0.73, 0.95
#: A line's height (the font's ascent + descent, 1.06 em in Chromium), rounded up, and the
#: padding viser puts around the text (a fifth of the line) in its background box.
LABEL_LINE_EM = 1.1
LABEL_PAD_FRACTION = 0.2
#: Space kept between two labels, CSS px.
LABEL_GAP_PX = 3.0


def label_size_px(text: str) -> tuple[float, float]:
    """(width, height) in CSS pixels of a label's background box, at most (a little more
    than viser draws: :data:`LABEL_EM_PX` and the advance widths above)."""
    em = 0.0
    for ch in text:
        if ch in _NARROW:
            em += _EM_NARROW
        elif ch in _WIDE or not ch.isascii():
            em += _EM_WIDE
        elif ch.isupper():
            em += _EM_UPPER
        else:
            em += _EM_DEFAULT
    line = LABEL_LINE_EM * LABEL_EM_PX
    pad = LABEL_PAD_FRACTION * line
    return em * LABEL_EM_PX + pad, line + pad


def label_offsets(w: float, h: float, rows: int = 6) -> list[tuple[float, float]]:
    """Where a label's bottom-left corner may go, relative to its anchor point, in pixels
    (y up), first choice first: above right of the point, below right, above left, below
    left, then stacked further up and down, right then left."""
    g = LABEL_GAP_PX
    out = [(0.0, 0.0), (0.0, -h - g), (-w, 0.0), (-w, -h - g)]
    for k in range(1, rows + 1):
        up, down = k * (h + g), -(k + 1) * (h + g)
        out += [(0.0, up), (0.0, down), (-w, up), (-w, down)]
    return out


def _overlap(a: np.ndarray, b: np.ndarray) -> float:
    """Overlapping area of two boxes (x0, y0, x1, y1)."""
    w = min(a[2], b[2]) - max(a[0], b[0])
    h = min(a[3], b[3]) - max(a[1], b[1])
    return max(w, 0.0) * max(h, 0.0)


def place_labels(texts, anchors: np.ndarray, px_per_m: float) -> np.ndarray:
    """World points for labels drawn with their bottom-left corner there (viser's
    ``bottom-left`` anchor) so that no two overlap on a top-down, north-up view of
    ``px_per_m`` pixels per metre or more (a zoom in only spreads them).

    Each label, in order (the first ones keep the best places), takes the first place of
    :func:`label_offsets` about its anchor whose box (:func:`label_size_px`, and
    ``LABEL_GAP_PX`` around it) meets no box placed before; where every place is taken, the
    one that overlaps least.

    Args:
        texts: K label texts.
        anchors: (K, 2) world points each label names (an agent's centre, a plan's end).
        px_per_m: the view's scale, the smallest it may be before the labels are placed
            again.

    Returns:
        (K, 2) world points of the labels' bottom-left corners.
    """
    anchors = np.asarray(anchors, dtype=np.float64).reshape(-1, 2)
    s = float(px_per_m)
    if not np.isfinite(s) or s <= 0:
        raise ValueError(f"px_per_m must be positive, got {px_per_m}")
    taken: list[np.ndarray] = []
    out = np.empty_like(anchors)
    g = LABEL_GAP_PX
    for i, (text, p) in enumerate(zip(texts, anchors, strict=True)):
        w, h = label_size_px(text)
        best, best_area = None, np.inf
        for dx, dy in label_offsets(w, h):
            x0, y0 = p[0] + dx / s, p[1] + dy / s
            box = np.array([x0, y0, x0 + w / s, y0 + h / s])
            grown = box + np.array([-g, -g, g, g]) / s
            area = sum(_overlap(grown, t) for t in taken)
            if area < best_area:
                best, best_area = box, area
            if area == 0.0:
                break
        taken.append(best)
        out[i] = best[:2]
    return out
