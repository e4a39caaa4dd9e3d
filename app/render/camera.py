"""Top-down framing of the dashboard camera (pure geometry, no viser calls).

viser has no orthographic camera: a top-down view is a perspective camera above the scene
looking straight down, north (+y) up. :func:`fit_top_down` places it so that a set of world
points fills the part of the canvas the panels leave free, with a margin; the panels are
described by :class:`Viewport` insets in CSS pixels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Width of viser's floating control panel ("large") plus its 15 px gap, CSS pixels.
CONTROL_PANEL_PX = 400.0
#: Height of the story banner floating over the top of the canvas, CSS pixels: its Story tab
#: ends 220-250 px down (one or two rows of outcome badges), plus a margin.
STORY_BANNER_PX = 270.0
#: Extra world margin around the framed points, metres.
MARGIN_M = 6.0
#: Smallest framed span, metres (a lone ego is not zoomed onto its bumper).
MIN_SPAN_M = 30.0


@dataclass(frozen=True)
class Viewport:
    """The browser's canvas and the panels floating over it.

    Attributes:
        width_px, height_px: canvas size in CSS pixels (what the browser reports).
        left_px, right_px, top_px, bottom_px: widths of the covered bands along each edge;
            framed points are kept inside the rectangle they leave free.
    """

    width_px: float
    height_px: float
    left_px: float = 0.0
    right_px: float = CONTROL_PANEL_PX
    top_px: float = STORY_BANNER_PX
    bottom_px: float = 0.0

    def __post_init__(self) -> None:
        if self.width_px <= 0 or self.height_px <= 0:
            raise ValueError(f"viewport must have a positive size, got {self.width_px} x "
                             f"{self.height_px}")

    @property
    def free(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) of the free rectangle in pixels (y down); the whole canvas when
        the panels would leave less than a third of it."""
        x0, x1 = self.left_px, self.width_px - self.right_px
        y0, y1 = self.top_px, self.height_px - self.bottom_px
        if x1 - x0 < self.width_px / 3:
            x0, x1 = 0.0, self.width_px
        if y1 - y0 < self.height_px / 3:
            y0, y1 = 0.0, self.height_px
        return (x0, y0, x1, y1)


@dataclass(frozen=True)
class TopDown:
    """A top-down camera pose in scene coordinates.

    Attributes:
        look_at: (2,) the ground point at the centre of the canvas.
        height_m: height of the camera above the ground.
        px_per_m: resulting scale at the ground.
    """

    look_at: np.ndarray
    height_m: float
    px_per_m: float

    @property
    def position(self) -> np.ndarray:
        """(3,) camera position (a hair south of the look-at point, so "up" stays +y)."""
        return np.array([self.look_at[0], self.look_at[1] - 1e-3 * self.height_m, self.height_m])


def fit_top_down(
    points_xy: np.ndarray,
    viewport: Viewport,
    fov_rad: float,
    margin_m: float = MARGIN_M,
    min_span_m: float = MIN_SPAN_M,
) -> TopDown:
    """The top-down camera that shows every point inside the viewport's free rectangle.

    Args:
        points_xy: (P, 2) scene points to frame (P >= 1).
        viewport: canvas size and panel insets.
        fov_rad: vertical field of view of the browser's camera.
        margin_m: world margin added on every side.
        min_span_m: the framed box is at least this wide and tall.
    """
    pts = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
    if len(pts) == 0 or not np.all(np.isfinite(pts)):
        raise ValueError("fit_top_down needs at least one finite point")
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    centre = 0.5 * (lo + hi)
    span = np.maximum(hi - lo, min_span_m)
    x0, y0, x1, y1 = viewport.free
    s = min((x1 - x0) / span[0], (y1 - y0) / span[1])  # pixels per metre
    # Half the canvas height in metres at the ground = height * tan(fov / 2).
    height = (viewport.height_px / 2) / (s * np.tan(fov_rad / 2))
    # Pixel offset of the free rectangle's centre from the canvas centre (y down).
    dx = 0.5 * (x0 + x1) - viewport.width_px / 2
    dy = 0.5 * (y0 + y1) - viewport.height_px / 2
    look_at = centre - np.array([dx / s, -dy / s])
    return TopDown(look_at, float(height), float(s))


def project_top_down(cam: TopDown, viewport: Viewport, xy: np.ndarray) -> np.ndarray:
    """(..., 2) scene points -> (..., 2) canvas pixels (x right, y down) under ``cam``."""
    d = np.asarray(xy, dtype=np.float64) - cam.look_at
    return np.stack(
        [viewport.width_px / 2 + d[..., 0] * cam.px_per_m,
         viewport.height_px / 2 - d[..., 1] * cam.px_per_m],
        axis=-1,
    )
