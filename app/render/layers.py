"""Scene layers: one batched viser node per layer, drawn from numpy arrays.

Everything here is drawing only (colours and helpers live in :mod:`cobev_app.render.style`). World
coordinates (values near 1000 m) are shifted by an ``origin`` before they reach viser, so
float32/float16 buffers keep centimetre precision. A :class:`Layers` object owns the nodes of one
client's scene; ``draw_*`` methods replace a layer's node (same name) and keep its visibility.
Where the browser fills the most (rays, boxes, candidates, shadow and forecast cells) the nodes
are unlit GLBs (:mod:`cobev_app.render.glb`: a software-WebGL frame of the opening scene takes
0.41-0.56 times what it takes with viser's own node types, ``benchmarks/bench_browser.py``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser

from cobev.geometry import box_corners
from cobev_app.render.glb import quads_glb, raster_glb, ribbon_quads, segments_glb
from cobev_app.render.style import (  # noqa: F401 - re-exported for draw, gui.tabs, tests
    BOX_HEIGHT_M,
    CHOSEN_COLOR,
    COLLIDE_COLOR,
    COMM_PALETTE,
    COMPARE_COLOR,
    DEFAULT_HIDDEN,
    DEFAULT_LANE,
    LABEL_SCALE,
    LANE_STYLE,
    LAYERS,
    LINE_PX_PER_M,
    MAP_BORDER_M,
    ROLE_COLORS,
    TOPK_COLOR,
    UNSEEN_COLOR,
    Z,
    box_outline_segments,
    class_rgba,
    close,
    composite_rgba,
    cross_segments,
    lift,
    place_labels,
    polyline_segments,
    scalar_rgba,
    score_colors,
    simplify_polyline,
    yaw_wxyz,
)

#: Lane boundaries are simplified to within this (the thinnest line is 5 cm wide): fewer
#: segments, each one line instance the browser draws every frame.
MAP_SIMPLIFY_M = 0.02
#: Raster layers drawn as flat-coloured cell rectangles (``cobev_app.render.glb``: one unlit,
#: single-sided pass); the others (the SDF's continuous scale) as images.
CELL_LAYERS = ("shadow", "forecast")
#: Ribbons are redrawn (and labels placed again) once the camera's scale moved more than this
#: many times away from the one they were drawn at (:meth:`Layers.set_px_per_m`).
RESCALE_TOLERANCE = 1.3


#: The picked candidate's line (:meth:`Layers.draw_picked`): cyan, apart from the blue chosen
#: plan, the score ramp, the compare view's orange and the never-seen magenta.
PICKED_COLOR = (0, 210, 255)


def _tile(color, n: int) -> np.ndarray:
    return np.tile(np.array(color, np.uint8), (n, 1))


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
        #: What each raster node shows: (RGBA image, row 0 = the raster's +y; (3,) scene pose
        #: of its centre; (height, width) in metres), whether drawn as cells or as an image.
        self.rasters: dict[str, tuple[np.ndarray, np.ndarray, tuple[float, float]]] = {}
        self._empty: set[str] = set()  # GLB nodes with nothing to draw (kept, hidden)
        #: Nodes whose layer is not their name's first part (children of other nodes).
        self._layer_of: dict[str, str] = {}
        #: The camera's scale at the ground, pixels per metre (ribbon widths follow it).
        self.px_per_m = LINE_PX_PER_M
        self._drawn_px_per_m: float | None = None  # the scale the ribbons were drawn at
        #: What the candidate ribbons draw: (world segments (M, 2, 2), height above the layer,
        #: (M, 3) colours, nominal thickness in metres at ``LINE_PX_PER_M``) per part.
        self.candidates: list[tuple] | None = None
        #: What the compare view's ribbons draw (the same parts as ``candidates``).
        self.compare: list[tuple] | None = None
        #: What the chosen plan's ribbon draws (layer ``plan``, the same parts as
        #: ``candidates``): shown when the candidates are hidden.
        self.plan: list[tuple] | None = None
        #: The labels of the ``labels`` and ``compare`` layers: layer -> (texts, (K, 2) world
        #: points they name); and the scale (pixels per metre) they were last placed for.
        self.label_sets: dict[str, tuple[tuple[str, ...], np.ndarray]] = {}
        self.label_px_per_m: float | None = None
        #: The boxes last drawn: world centres, headings, lengths, widths, (K, 3) colours.
        self.boxes: tuple[np.ndarray, ...] | None = None
        #: The rays last drawn: (R, 2, 2) world segments, (R, 3) colours.
        self.rays: tuple[np.ndarray, np.ndarray] | None = None

    def layer_of(self, name: str) -> str:
        """The layer a node belongs to: its name's first part unless attached elsewhere."""
        return self._layer_of.get(name, name.split("/")[1])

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
            self.forget(name).remove()

    def forget(self, name: str):
        """Stop tracking node ``name``; returns its handle (the caller removes it, or its
        parent's removal does)."""
        self.rasters.pop(name, None)
        self._empty.discard(name)
        self._layer_of.pop(name, None)
        return self.handles.pop(name)

    def attach(self, name: str, layer: str, data: bytes | None) -> None:
        """A GLB node ``name`` (a child of a node outside the layers, e.g. a gizmo: it moves
        with its parent in the browser) shown and hidden with ``layer``."""
        self._layer_of[name] = layer
        self._glb(name, data)

    def _glb(self, name: str, data: bytes | None, position=(0.0, 0.0, 0.0), wxyz=(1, 0, 0, 0)):
        """One GLB node (``cobev_app.render.glb``), its data replaced in place when it exists (the
        browser keeps the node: no flicker, the parse needs no image decode); hidden when
        ``data`` is None."""
        layer = self.layer_of(name)
        handle = self.handles.get(name)
        visible = self.visible[layer] and data is not None
        if data is None:
            self._empty.add(name)
        else:
            self._empty.discard(name)
        if handle is None:
            if data is None:
                return
            handle = self.scene.add_glb(
                name, data, position=tuple(position), wxyz=tuple(wxyz),
                cast_shadow=False, receive_shadow=False, visible=visible,
            )
            self._put(name, handle)
            return
        if data is not None and handle.glb_data != data:
            handle.glb_data = data
        if not close(handle.position, position, 1e-4):
            handle.position = tuple(position)
        if not close(handle.wxyz, wxyz, 1e-7):
            handle.wxyz = tuple(wxyz)
        if handle.visible != visible:
            handle.visible = visible

    def set_visible(self, layer: str, visible: bool) -> None:
        """Show or hide every node of ``layer``."""
        if layer not in self.visible:
            raise KeyError(f"unknown layer {layer!r}; layers: {', '.join(LAYERS)}")
        self.visible[layer] = bool(visible)
        for name, handle in self.handles.items():
            if self.layer_of(name) == layer:
                # A GLB node without data (nothing to draw) stays hidden.
                handle.visible = bool(visible) and name not in self._empty

    def local(self, xy: np.ndarray) -> np.ndarray:
        """World (..., 2) -> scene coordinates (..., 2)."""
        return np.asarray(xy, dtype=np.float64) - self.origin

    def _segments(self, name: str, segs, colors, thickness: float, dz=0.0) -> None:
        """One line-segment node, ``thickness`` metres drawn as ``LINE_PX_PER_M`` pixels per
        metre (screen units: one draw call per node, no anti-aliasing fringe pass); an existing
        node gets its points and colours updated in place, and only what changed is sent (the
        browser keeps the node, no remount). ``dz``: height above the layer's, a float or one
        per point (N, 2)."""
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
        points = lift(self.local(segs), Z[layer] + dz)
        handle = self.handles.get(name)
        if handle is not None:
            if handle.points.shape != points.shape or not np.array_equal(handle.points, points):
                handle.points = points
            if handle.colors.shape != colors.shape or not np.array_equal(handle.colors, colors):
                handle.colors = colors
            if handle.visible != visible:
                handle.visible = visible
            return
        handle = self.scene.add_line_segments(
            name,
            points,
            colors,
            thickness=max(1.0, round(thickness * LINE_PX_PER_M, 1)),
            thickness_units="screen",
            visible=visible,
        )
        self._put(name, handle)

    # ------------------------------------------------------------------ layers
    def draw_map(self, boundaries: Sequence) -> None:
        """Lane boundaries in two line-segment nodes: ``/map/borders`` (way types at least
        ``MAP_BORDER_M`` thick: curbs, thick lines, stop lines) and ``/map/markings`` (the
        rest), each segment in its way type's colour, each node as thick as its thickest type;
        every polyline simplified to within ``MAP_SIMPLIFY_M``."""
        self._clear("/map/")
        groups: dict[str, tuple[list[np.ndarray], list[np.ndarray], list[float]]] = {}
        for b in boundaries:
            if len(b.points) >= 2:
                color, thick = LANE_STYLE.get(b.type or "none", DEFAULT_LANE)
                segs = polyline_segments(simplify_polyline(b.points, MAP_SIMPLIFY_M))
                segs_, cols, thicks = groups.setdefault(
                    "borders" if thick >= MAP_BORDER_M else "markings", ([], [], [])
                )
                segs_.append(segs)
                cols.append(_tile(color, len(segs)))
                thicks.append(thick)
        for node, (segs, cols, thicks) in sorted(groups.items()):
            self._segments(
                f"/map/{node}", np.concatenate(segs), np.concatenate(cols), max(thicks)
            )

    def draw_agents(
        self, xy, yaw, length, width, colors: np.ndarray, unseen: np.ndarray, attached=None
    ) -> None:
        """Agent boxes (flat tops, one node), their outlines, and unseen agents ringed.

        Args:
            xy, yaw, length, width: (K, 2), (K,), (K,), (K,) world-frame boxes.
            colors: (K, 3) uint8 role colours.
            unseen: (K,) bool, agents the ego never saw during the observation window.
            attached: (K,) bool, boxes drawn elsewhere (under their gizmo, :meth:`attach`),
                or None.
        """
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        k = len(xy)
        # Flat unlit tops (one GLB node): the view is top-down, and the colours land exactly
        # (a lit box's top is shaded by the environment map, and costs the physically based
        # shader per pixel).
        self.boxes = (xy, np.asarray(yaw, float).reshape(-1), np.asarray(length, float).reshape(-1),
                      np.asarray(width, float).reshape(-1), np.asarray(colors, np.uint8).reshape(-1, 3))
        own = np.ones(k, bool) if attached is None else ~np.asarray(attached, bool).reshape(-1)
        data = None
        if own.any():
            corners = box_corners(
                self.local(xy[own]), np.asarray(yaw, float).reshape(-1)[own],
                np.asarray(length, float).reshape(-1)[own],
                np.asarray(width, float).reshape(-1)[own],
            )
            tops = np.concatenate([corners, np.full(corners.shape[:2] + (1,), BOX_HEIGHT_M)], -1)
            data = quads_glb(tops, np.asarray(colors, np.uint8).reshape(-1, 3)[own])
        self._glb("/agents/boxes", data)
        outline = box_outline_segments(xy, yaw, length, width) if k else np.zeros((0, 5, 2, 2))
        seg_colors = np.repeat((np.asarray(colors, np.float64) * 0.55).astype(np.uint8), 5, axis=0)
        self._segments(
            "/agents/outline", outline.reshape(-1, 2, 2), seg_colors, 0.12, BOX_HEIGHT_M + 0.01
        )
        ring = (
            box_outline_segments(
                xy[unseen], yaw[unseen], length[unseen] + 1.4, width[unseen] + 1.4
            )[:, :4].reshape(-1, 2, 2)
            if np.any(unseen)
            else np.zeros((0, 2, 2))
        )
        self._segments("/agents/unseen", ring, _tile(UNSEEN_COLOR, len(ring)), 0.3, 0.05)

    def draw_labels(self, texts: Sequence[str], xy: np.ndarray) -> None:
        """Text labels (a handful: the ego, the communicators, unseen and added agents) naming
        world points, placed beside them so that no two labels overlap (:meth:`_sync_labels`)."""
        self.label_sets["labels"] = (tuple(texts), np.asarray(xy, np.float64).reshape(-1, 2))
        self._sync_labels()

    def _sync_labels(self) -> None:
        """Every label of the ``labels`` and ``compare`` layers at the place
        :func:`cobev_app.render.style.place_labels` gives it, the labels first (in their
        order), then the compare view's: laid out for the smallest scale the camera may reach
        before the next re-layout (``RESCALE_TOLERANCE`` below the scale the ribbons were drawn
        at, :meth:`set_px_per_m`). Existing labels are updated in place, extra ones removed."""
        items = []  # (node name, layer, text, anchor)
        for layer, prefix in (("labels", "/labels/"), ("compare", "/compare/label_")):
            texts, xy = self.label_sets.get(layer, ((), np.zeros((0, 2))))
            items += [(f"{prefix}{i}", layer, t, p)
                      for i, (t, p) in enumerate(zip(texts, xy, strict=True))]
        keep = {name for name, *_ in items}
        for name in [n for n in self.handles if n.startswith(("/labels/", "/compare/label_"))
                     and n not in keep]:
            self.handles.pop(name).remove()
        if not items:
            return
        scale = (self._drawn_px_per_m or self.px_per_m) / RESCALE_TOLERANCE
        texts = [t for _, _, t, _ in items]
        at = place_labels(texts, np.array([p for *_, p in items]), scale)
        self.label_px_per_m = scale
        for (name, layer, text, _), p in zip(items, at, strict=True):
            pos = np.array([*self.local(p), Z["labels"]])
            handle = self.handles.get(name)
            if handle is None:
                self._put(name, self.scene.add_label(
                    name, text, position=pos, font_screen_scale=LABEL_SCALE,
                    anchor="bottom-left", visible=self.visible[layer]))
                continue
            if handle.text != text:
                handle.text = text
            if not close(handle.position, pos, 1e-3):
                handle.position = pos

    def draw_rays(
        self, segments: Sequence[np.ndarray], colors: Sequence[tuple[int, int, int]]
    ) -> None:
        """Lidar rays of several sensors in one node: ``segments[s]`` is (R_s, 2, 2) world."""
        segs = np.concatenate(list(segments), axis=0) if segments else np.zeros((0, 2, 2))
        cols = (
            np.concatenate([_tile(c, len(s)) for s, c in zip(segments, colors, strict=True)])
            if segments
            else np.zeros((0, 3), np.uint8)
        )
        self.rays = (segs, cols)
        # One-pixel GL lines (a GLB line primitive): a screen-space line's quad and fragment
        # shader cost several times as much per pixel, for the same one-pixel ray.
        data = None
        if len(segs):
            data = segments_glb(lift(self.local(segs), Z["rays"]), cols)
        self._glb("/rays/all", data)

    def draw_rasters(
        self,
        layer: str,
        images: Sequence[np.ndarray],
        poses: Sequence[np.ndarray],
        size_m: tuple[float, float],
    ) -> None:
        """Agent-centred RGBA rasters placed at their grid poses, one node each: the cell
        rectangles of a :data:`CELL_LAYERS` raster as flat-coloured quads
        (``cobev_app.render.glb``), any other raster as an image.

        Args:
            layer: "shadow", "forecast" or "sdf".
            images: (H, W, 4) uint8 each, row 0 = agent +y (docs/conventions.md, BEV grid).
            poses: (3,) world grid pose of each raster (the grid centre and its heading).
            size_m: (height along agent y, width along agent x) in metres.
        """
        keep = {f"/{layer}/{i}" for i in range(len(images))}
        for name in [n for n in self.handles if n.startswith(f"/{layer}/") and n not in keep]:
            self.forget(name).remove()
        for i, (img, pose) in enumerate(zip(images, poses, strict=True)):
            img = np.ascontiguousarray(np.asarray(img, dtype=np.uint8))
            pos = np.zeros(3)
            pos[:2] = self.local(np.asarray(pose[:2]))
            pos[2] = Z[layer] - 0.005 * i
            name = f"/{layer}/{i}"
            wxyz = yaw_wxyz(float(pose[2]))
            last = self.rasters.get(name)
            self.rasters[name] = (img, pos, (float(size_m[0]), float(size_m[1])))
            if layer in CELL_LAYERS:
                same = last is not None and last[2] == self.rasters[name][2] and (
                    np.array_equal(last[0], img)
                )
                data = self.handles[name].glb_data if same and name in self.handles else (
                    raster_glb(img, size_m[1], size_m[0])
                )
                self._glb(name, data, pos, wxyz)
                continue
            # viser draws an image's row 0 at the node's local -y (image rows grow downwards,
            # seen from above): flipped, the raster's row 0 lands at the agent's +y.
            flipped = np.ascontiguousarray(img[::-1])
            handle = self.handles.get(name)
            if handle is not None:  # one textured quad per raster, its texture replaced
                if not np.array_equal(handle.image, flipped):
                    handle.image = flipped
                if handle.render_width != size_m[1]:
                    handle.render_width = size_m[1]
                if handle.render_height != size_m[0]:
                    handle.render_height = size_m[0]
                if not close(handle.position, pos, 1e-4):
                    handle.position = pos
                if not close(handle.wxyz, wxyz, 1e-7):
                    handle.wxyz = wxyz
                if handle.visible != self.visible[layer]:
                    handle.visible = self.visible[layer]
                continue
            handle = self.scene.add_image(
                name,
                flipped,
                render_width=size_m[1],
                render_height=size_m[0],
                format="png",
                wxyz=wxyz,
                position=pos,
                cast_shadow=False,
                receive_shadow=False,
                visible=self.visible[layer],
            )
            self._put(name, handle)

    def draw_composite(
        self,
        layer: str,
        images: Sequence[np.ndarray],
        poses: Sequence[np.ndarray],
        size_m: tuple[float, float],
        res_m: float | None = None,
    ) -> None:
        """Several agent-centred rasters of one layer (the shadows of the ego and its linked
        supporters, their forecasts) as one north-up raster node, cropped to what is not
        transparent (``style.composite_rgba``, in cells of ``res_m``; other arguments as
        :meth:`draw_rasters`). A single raster is drawn as it is (no resampling)."""
        if len(images) == 1:
            self.draw_rasters(layer, images, poses, size_m)
            return
        comp = (
            composite_rgba(list(images), list(poses), size_m, res_m) if len(images) else None
        )
        if comp is None:
            self._clear(f"/{layer}/")
            return
        img, (x0, y0, x1, y1) = comp
        centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
        self.draw_rasters(layer, [img], [centre], (y1 - y0, x1 - x0))

    def draw_candidates(
        self,
        poses_world: np.ndarray,
        scores: np.ndarray,
        colliding: np.ndarray,
        topk: np.ndarray,
        chosen: int | None,
        start_xy: np.ndarray,
    ) -> None:
        """The ego's trajectory candidates: all coloured by fused score (rank: red = worst,
        green = best), the top-k drawn on top with a dark outline and a red X at the end of
        each of them that collides (ground truth; the other candidates stay quiet, uncrossed),
        in one node, ``/candidates/all``; the chosen one thick blue in its own node of layer
        ``plan``, ``/plan/chosen`` (hiding the candidates keeps it). Flat ribbons as wide as
        the nominal thicknesses in pixels at the camera's scale (:meth:`set_px_per_m`).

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
        colors = score_colors(scores)
        top = np.asarray(topk, dtype=int)
        crossed = np.zeros(n, bool)
        crossed[top] = True
        crossed &= np.asarray(colliding, bool)
        cross = cross_segments(pts[crossed, -1], 0.35)
        top_segs = segs[top].reshape(-1, 2, 2) if len(top) else np.zeros((0, 2, 2))
        best = segs[[chosen]].reshape(-1, 2, 2) if chosen is not None else np.zeros((0, 2, 2))
        # One node of flat ribbons (``cobev_app.render.glb``: a screen-space line costs several
        # times as much per segment), depth keeping the order: every candidate < the top-k's dark
        # outline < the top-k in their colours < (the chosen plan, layer "plan") < the X's.
        # Widths are the nominal thicknesses in pixels at the camera's current scale
        # (``px_per_m``).
        parts = [
            (segs.reshape(-1, 2, 2), 0.0, np.repeat(colors, t, axis=0), 0.12),
            (top_segs, 0.05, _tile(TOPK_COLOR, len(top_segs)), 0.38),
            (top_segs, 0.08, np.repeat(colors[top], t, axis=0), 0.18),
            (cross, 0.15, _tile(COLLIDE_COLOR, len(cross)), 0.12),
        ]
        self.candidates = parts
        self.plan = [(best, 0.0, _tile(CHOSEN_COLOR, len(best)), 0.38)]
        self._draw_candidates()

    def draw_picked(self, poses_world: np.ndarray | None, start_xy: np.ndarray) -> None:
        """The candidate picked in the Talk tab (or clicked on the canvas): its (T, 3) world
        poses as a cyan line over every candidate ribbon, from ``start_xy`` (the ego at
        t = 0); None clears it. Shown and hidden with the candidates layer."""
        segs = np.zeros((0, 2, 2))
        if poses_world is not None:
            pts = np.concatenate([np.asarray(start_xy, float)[None],
                                  np.asarray(poses_world)[:, :2]])
            segs = np.stack([pts[:-1], pts[1:]], axis=1)  # Shape: (T, 2, 2)
        self._segments("/candidates/picked", segs, _tile(PICKED_COLOR, len(segs)), 0.3, 0.2)

    def _draw_candidates(self) -> None:
        self._draw_ribbons("/candidates/all", self.candidates, "candidates")
        self._draw_ribbons("/plan/chosen", self.plan, "plan")

    def _draw_ribbons(self, name: str, parts: list[tuple] | None, layer: str) -> None:
        """One GLB node of flat ribbons from ``parts`` ((segments, dz, colours, nominal
        thickness) each), as wide as the thicknesses in pixels at the camera's scale."""
        if parts is None:
            return
        scale = LINE_PX_PER_M / self.px_per_m  # metres per nominal metre of thickness
        quads, cols = [], []
        for segs, dz, colors, thickness in parts:
            if len(segs):
                lifted = lift(self.local(segs), Z[layer] + dz)
                quads.append(ribbon_quads(lifted, thickness * scale))
                cols.append(np.asarray(colors, np.uint8).reshape(-1, 3))
        data = quads_glb(np.concatenate(quads), np.concatenate(cols)) if quads else None
        self._drawn_px_per_m = self.px_per_m
        self._glb(name, data)

    def draw_compare(self, plans: Sequence[np.ndarray], start_xy: np.ndarray,
                     box: np.ndarray | None, texts: Sequence[str], at: np.ndarray) -> None:
        """The compare view's second plan (layer ``compare``): its (T, 3) world poses as a wide
        orange band outlined dark, beneath the chosen plan's blue, from ``start_xy`` (the ego
        at t = 0); ``box`` the ego's box on it at the current time, (5, 2, 2) outline segments
        or None; ``texts`` naming world points ``at`` (K, 2), each plan's mode and outcome at
        its end, placed clear of every other label (:meth:`_sync_labels`). An empty ``plans``
        clears it."""
        parts: list[tuple] = []
        for poses in plans:
            pts = np.concatenate([np.asarray(start_xy, float)[None], np.asarray(poses)[:, :2]])
            segs = np.stack([pts[:-1], pts[1:]], axis=1)  # Shape: (T, 2, 2)
            # A band about twice as wide as the blue chosen plan, beneath it: where the two
            # plans run together (a fused plan that only brakes) the orange still shows.
            parts += [(segs, 0.0, _tile(TOPK_COLOR, len(segs)), 1.0),
                      (segs, 0.01, _tile(COMPARE_COLOR, len(segs)), 0.85)]
        self.compare = parts
        self._draw_ribbons("/compare/plan", parts if parts else None, "compare")
        if not parts:
            self._glb("/compare/plan", None)
        outline = np.zeros((0, 2, 2)) if box is None else np.asarray(box).reshape(-1, 2, 2)
        self._segments("/compare/box", outline, _tile(COMPARE_COLOR, len(outline)), 0.2,
                       BOX_HEIGHT_M)
        self.label_sets["compare"] = (tuple(texts),
                                      np.asarray(at, dtype=np.float64).reshape(-1, 2))
        self._sync_labels()

    def needs_rescale(self, px_per_m: float, tolerance: float = RESCALE_TOLERANCE) -> bool:
        """True when ribbons drawn at another scale moved more than ``tolerance`` times
        away from ``px_per_m``."""
        drawn = self._drawn_px_per_m
        return drawn is not None and px_per_m > 0 and (
            max(drawn / px_per_m, px_per_m / drawn) > tolerance
        )

    def set_px_per_m(self, px_per_m: float, tolerance: float = RESCALE_TOLERANCE) -> bool:
        """The camera's scale at the ground (pixels per metre): ribbon widths follow it once it
        moved by more than ``tolerance`` times since they were drawn, and the labels are placed
        again for it; True when redrawn."""
        if not np.isfinite(px_per_m) or px_per_m <= 0:
            return False
        self.px_per_m = float(px_per_m)
        if not self.needs_rescale(px_per_m, tolerance):
            return False
        self._draw_candidates()
        self._draw_ribbons("/compare/plan", self.compare or None, "compare")
        self._sync_labels()
        return True

    def draw_links(self, segments: np.ndarray, colors) -> None:
        """Communication links: (L, 2, 2) world segments ego -> supporter, in its colour."""
        cols = np.asarray(colors, np.uint8).reshape(-1, 3)
        self._segments("/links/all", np.asarray(segments).reshape(-1, 2, 2), cols, 0.5)

    def clear_layer(self, layer: str) -> None:
        """Remove every node of a layer (e.g. when the data for it is missing)."""
        self._clear(f"/{layer}/")
