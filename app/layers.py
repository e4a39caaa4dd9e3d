"""Scene layers: one batched viser node per layer, drawn from numpy arrays.

Everything here is drawing only. World coordinates (values near 1000 m) are shifted by an
``origin`` before they reach viser, so float32/float16 buffers keep centimetre precision.
A :class:`Layers` object owns the nodes of one client's scene; ``draw_*`` methods replace a
layer's node (same name) and keep its visibility toggle.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser

from cobev.geometry import box_corners

#: Layer names, in the order the panel lists their toggles.
LAYERS = (
    "map",
    "agents",
    "rays",
    "shadow",
    "forecast",
    "sdf",
    "candidates",
)

#: Layers hidden until the user switches them on (they cover the others).
DEFAULT_HIDDEN = ("sdf",)

#: RGB colours of agent roles.
ROLE_COLORS = {
    "ego": (220, 40, 40),
    "comm": (40, 110, 230),
    "idle": (120, 160, 210),  # communication-capable but switched off
    "other": (150, 150, 150),
    "pedestrian": (245, 150, 30),
    "added": (30, 150, 80),  # occluders / pedestrians the user inserted
}
UNSEEN_COLOR = (230, 0, 200)
#: Per-communicator colours (paper Fig. 3: blue, purple, yellow).
COMM_PALETTE = ((40, 110, 230), (150, 60, 200), (230, 190, 30), (30, 180, 190), (120, 80, 40))

#: Map way type -> (colour, thickness m, z).
_LANE_STYLE = {
    "curbstone": ((60, 60, 60), 0.25),
    "road_border": ((60, 60, 60), 0.25),
    "guard_rail": ((60, 60, 60), 0.25),
    "line_thick": ((110, 110, 110), 0.2),
    "line_thin": ((140, 140, 140), 0.12),
    "virtual": ((190, 205, 230), 0.06),
    "stop_line": ((200, 80, 80), 0.2),
    "pedestrian_marking": ((220, 190, 60), 0.15),
}
_DEFAULT_LANE = ((170, 170, 170), 0.08)

_Z = {
    "map": 0.0,
    "sdf": -0.06,
    "forecast": -0.04,
    "shadow": -0.02,
    "rays": 0.05,
    "candidates": 0.1,
    "agents": 0.0,
}
_BOX_HEIGHT_M = 1.5


def yaw_wxyz(yaw: np.ndarray | float) -> np.ndarray:
    """Quaternions (..., 4) of rotations by ``yaw`` about +z."""
    yaw = np.asarray(yaw, dtype=np.float64)
    return np.stack([np.cos(yaw / 2), np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2)], -1)


def polyline_segments(points: np.ndarray) -> np.ndarray:
    """(P, 2) polyline -> (P-1, 2, 2) segments."""
    return np.stack([points[:-1], points[1:]], axis=1)


def lift(segments: np.ndarray, z: float) -> np.ndarray:
    """(N, 2, 2) planar segments -> (N, 2, 3) at height ``z``."""
    out = np.empty(segments.shape[:-1] + (3,), dtype=np.float32)
    out[..., :2] = segments
    out[..., 2] = z
    return out


def box_outline_segments(xy, yaw, length, width) -> np.ndarray:
    """(K, 5, 2, 2) outline (4 edges + heading tick) of K oriented boxes."""
    corners = box_corners(xy, yaw, length, width)  # Shape: (K, 4, 2)
    edges = np.stack([corners, np.roll(corners, -1, axis=1)], axis=2)  # Shape: (K, 4, 2, 2)
    nose = 0.5 * (corners[:, 0] + corners[:, 1])
    tick = np.stack([np.asarray(xy, dtype=np.float64), nose], axis=1)[:, None]
    return np.concatenate([edges, tick], axis=1)


def class_rgba(classes: np.ndarray, colors: dict[int, tuple[int, int, int, int]]) -> np.ndarray:
    """(H, W) class raster -> (H, W, 4) uint8 RGBA using a class -> colour table."""
    lut = np.zeros((256, 4), dtype=np.uint8)
    for cls, rgba in colors.items():
        lut[int(cls)] = rgba
    return lut[classes]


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
    """(N,) scores -> (N, 3) uint8, red for the lowest (most dangerous) to green for the highest."""
    scores = np.asarray(scores, dtype=np.float64)
    finite = np.isfinite(scores)
    if not finite.any():
        return np.tile(np.array([[120, 120, 120]], np.uint8), (len(scores), 1))
    lo, hi = scores[finite].min(), scores[finite].max()
    s = np.where(finite, (scores - lo) / max(hi - lo, 1e-9), 0.0)
    return np.stack([230 * (1 - s), 60 + 150 * s, 60 + 0 * s], -1).astype(np.uint8)


_CUBE_V = np.array(
    [[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (0.0, 1.0)], dtype=np.float32
)
_CUBE_F = np.array(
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


class Layers:
    """The scene nodes of one client: one node (or a fixed handful) per layer.

    Args:
        scene: a viser ``SceneApi`` (``client.scene`` for a per-client view).
        origin: (2,) world point drawn at the scene origin.
    """

    def __init__(self, scene: viser.SceneApi, origin: np.ndarray) -> None:
        self.scene = scene
        self.origin = np.asarray(origin, dtype=np.float64)
        self.visible = {name: name not in DEFAULT_HIDDEN for name in LAYERS}
        self.handles: dict[str, viser.SceneNodeHandle] = {}
        self._keys: dict[str, object] = {}

    def changed(self, layer: str, key: object) -> bool:
        """True (and remember ``key``) unless ``layer`` was last drawn from the same ``key``."""
        if self._keys.get(layer, object()) == key:
            return False
        self._keys[layer] = key
        return True

    # ------------------------------------------------------------------ bookkeeping
    def _put(self, name: str, handle: viser.SceneNodeHandle) -> None:
        self.handles[name] = handle

    def _clear(self, prefix: str) -> None:
        for name in [n for n in self.handles if n.startswith(prefix)]:
            self.handles.pop(name).remove()

    def set_visible(self, layer: str, visible: bool) -> None:
        """Show or hide every node of ``layer``."""
        if layer not in self.visible:
            raise KeyError(f"unknown layer {layer!r}; layers: {', '.join(LAYERS)}")
        self.visible[layer] = bool(visible)
        for name, handle in self.handles.items():
            if name.split("/")[1] == layer:
                handle.visible = bool(visible)

    def local(self, xy: np.ndarray) -> np.ndarray:
        """World (..., 2) -> scene coordinates (..., 2)."""
        return np.asarray(xy, dtype=np.float64) - self.origin

    def _segments(self, name: str, segs: np.ndarray, colors, thickness: float) -> None:
        layer = name.split("/")[1]
        if len(segs) == 0:  # viser needs at least one segment; draw a hidden dummy
            segs = np.zeros((1, 2, 2))
            colors = np.zeros((1, 2, 3), np.uint8)
            visible = False
        else:
            visible = self.visible[layer]
        colors = np.asarray(colors, dtype=np.uint8)
        if colors.ndim == 2:  # (N, 3) per segment -> (N, 2, 3)
            colors = np.repeat(colors[:, None], 2, axis=1)
        handle = self.scene.add_line_segments(
            name, lift(self.local(segs), _Z[layer]), colors, thickness=thickness, visible=visible
        )
        self._put(name, handle)

    # ------------------------------------------------------------------ layers
    def draw_map(self, boundaries: Sequence) -> None:
        """Lane boundaries by way type, one line-segment node per type."""
        self._clear("/map/")
        groups: dict[str, list[np.ndarray]] = {}
        for b in boundaries:
            if len(b.points) >= 2:
                groups.setdefault(b.type or "none", []).append(polyline_segments(b.points))
        for way_type, parts in sorted(groups.items()):
            color, thick = _LANE_STYLE.get(way_type, _DEFAULT_LANE)
            segs = np.concatenate(parts, axis=0)
            self._segments(
                f"/map/{way_type}", segs, np.tile(np.array(color, np.uint8), (len(segs), 1)), thick
            )

    def draw_agents(self, xy, yaw, length, width, colors: np.ndarray, unseen: np.ndarray) -> None:
        """Agent boxes (one batched mesh), their outlines, and unseen agents ringed.

        Args:
            xy, yaw, length, width: (K, 2), (K,), (K,), (K,) world-frame boxes.
            colors: (K, 3) uint8 role colours.
            unseen: (K,) bool, agents the ego never saw during the observation window.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        k = len(xy)
        if k:
            pos = np.zeros((k, 3), np.float32)
            pos[:, :2] = self.local(xy)
            scales = np.stack([length, width, np.full(k, _BOX_HEIGHT_M)], -1).astype(np.float32)
            handle = self.scene.add_batched_meshes_simple(
                "/agents/boxes",
                _CUBE_V,
                _CUBE_F,
                yaw_wxyz(yaw).astype(np.float32),
                pos,
                batched_scales=scales,
                batched_colors=np.asarray(colors, np.uint8),
                flat_shading=True,
                cast_shadow=False,
                receive_shadow=False,
                lod="off",
                visible=self.visible["agents"],
            )
            self._put("/agents/boxes", handle)
        elif "/agents/boxes" in self.handles:
            self.handles["/agents/boxes"].visible = False
        outline = box_outline_segments(xy, yaw, length, width) if k else np.zeros((0, 5, 2, 2))
        seg_colors = np.repeat((np.asarray(colors, np.float64) * 0.6).astype(np.uint8), 5, axis=0)
        self._segments("/agents/outline", outline.reshape(-1, 2, 2), seg_colors, 0.12)
        ring = (
            box_outline_segments(
                xy[unseen], yaw[unseen], length[unseen] + 1.2, width[unseen] + 1.2
            )[:, :4].reshape(-1, 2, 2)
            if np.any(unseen)
            else np.zeros((0, 2, 2))
        )
        self._segments(
            "/agents/unseen", ring, np.tile(np.array(UNSEEN_COLOR, np.uint8), (len(ring), 1)), 0.25
        )

    def draw_rays(
        self, segments: Sequence[np.ndarray], colors: Sequence[tuple[int, int, int]]
    ) -> None:
        """Lidar rays of several sensors in one node: ``segments[s]`` is (R_s, 2, 2) world."""
        segs = np.concatenate([s for s in segments], axis=0) if segments else np.zeros((0, 2, 2))
        cols = (
            np.concatenate(
                [
                    np.tile(np.array(c, np.uint8), (len(s), 1))
                    for s, c in zip(segments, colors, strict=True)
                ]
            )
            if segments
            else np.zeros((0, 3), np.uint8)
        )
        self._segments("/rays/all", segs, cols, 0.04)

    def draw_rasters(
        self,
        layer: str,
        images: Sequence[np.ndarray],
        poses: Sequence[np.ndarray],
        size_m: tuple[float, float],
    ) -> None:
        """Agent-centred RGBA rasters placed at their grid poses (one image node each).

        Args:
            layer: "shadow", "forecast" or "sdf".
            images: (H, W, 4) uint8 each, row 0 = agent +y (docs/conventions.md, BEV grid).
            poses: (3,) world grid pose of each raster (the grid centre and its heading).
            size_m: (height along agent y, width along agent x) in metres.
        """
        keep = {f"/{layer}/{i}" for i in range(len(images))}
        for name in [n for n in self.handles if n.startswith(f"/{layer}/") and n not in keep]:
            self.handles.pop(name).remove()
        for i, (img, pose) in enumerate(zip(images, poses, strict=True)):
            pos = np.zeros(3)
            pos[:2] = self.local(np.asarray(pose[:2]))
            pos[2] = _Z[layer] - 0.005 * i
            handle = self.scene.add_image(
                f"/{layer}/{i}",
                np.ascontiguousarray(img),
                render_width=size_m[1],
                render_height=size_m[0],
                format="png",
                wxyz=yaw_wxyz(float(pose[2])),
                position=pos,
                cast_shadow=False,
                receive_shadow=False,
                visible=self.visible[layer],
            )
            self._put(f"/{layer}/{i}", handle)

    def draw_candidates(
        self,
        poses_world: np.ndarray,
        scores: np.ndarray,
        colliding: np.ndarray,
        topk: np.ndarray,
        chosen: int | None,
        start_xy: np.ndarray,
    ) -> None:
        """The ego's trajectory candidates: all coloured by fused score, colliding ones marked,
        the top-k thicker and the chosen one highlighted.

        Args:
            poses_world: (N, T, 3) world-frame candidate poses at the planning steps.
            scores: (N,) fused scores (higher = safer), NaN where none.
            colliding: (N,) bool ground-truth collisions.
            topk: (k,) candidate indices, best first.
            chosen: the selected candidate (usually ``topk[0]``) or None.
            start_xy: (2,) the ego's position at t = 0 (every candidate starts there).
        """
        n = len(poses_world)
        pts = np.concatenate(
            [np.broadcast_to(np.asarray(start_xy)[None, None], (n, 1, 2)), poses_world[..., :2]],
            axis=1,
        )  # Shape: (N, T+1, 2)
        segs = np.stack([pts[:, :-1], pts[:, 1:]], axis=2)  # Shape: (N, T, 2, 2)
        t = segs.shape[1]
        cols = np.repeat(score_colors(scores), t, axis=0)
        self._segments("/candidates/all", segs.reshape(-1, 2, 2), cols, 0.08)
        hit = np.asarray(colliding, bool)
        ends = pts[hit, -1]
        cross = (
            np.concatenate(
                [
                    np.stack([ends + [-0.6, -0.6], ends + [0.6, 0.6]], 1),
                    np.stack([ends + [-0.6, 0.6], ends + [0.6, -0.6]], 1),
                ]
            )
            if len(ends)
            else np.zeros((0, 2, 2))
        )
        self._segments(
            "/candidates/collisions",
            cross,
            np.tile(np.array([200, 0, 0], np.uint8), (len(cross), 1)),
            0.2,
        )
        top = np.asarray(topk, dtype=int)
        top_segs = segs[top].reshape(-1, 2, 2) if len(top) else np.zeros((0, 2, 2))
        self._segments(
            "/candidates/topk",
            top_segs,
            np.tile(np.array([20, 20, 20], np.uint8), (len(top_segs), 1)),
            0.16,
        )
        best = segs[[chosen]].reshape(-1, 2, 2) if chosen is not None else np.zeros((0, 2, 2))
        self._segments(
            "/candidates/chosen",
            best,
            np.tile(np.array([0, 200, 255], np.uint8), (len(best), 1)),
            0.35,
        )

    def clear_layer(self, layer: str) -> None:
        """Remove every node of a layer (e.g. when the data for it is missing)."""
        self._clear(f"/{layer}/")
