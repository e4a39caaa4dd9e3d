"""The scene of one client: :class:`Canvas` draws a session's frame and pipeline result into
its layers (``cobev_app.render``), keeps a gizmo for the placed agent being edited (none
otherwise) with its box riding on it, and turns a click on the canvas into a world point. The client's ``redraw``
(``cobev_app.controller.ClientApp``) calls it inside one ``client.atomic()`` window with the
camera (``cobev_app.camera_control``)."""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
import viser

from cobev.geometry import box_corners
from cobev_app.model.state import FrameView, played_view
from cobev_app.render import draw
from cobev_app.render.glb import keeper_glbs, quads_glb
from cobev_app.render.layers import BOX_HEIGHT_M, Layers, close, yaw_wxyz


class Canvas:
    """The scene nodes of one client and how the session's state becomes them.

    Args:
        client: the viser client (its own scene).
        session: its ``cobev_app.model.session.Session``.
        on_select_at: ``on_select_at(x, y)``, a click on the canvas at world (x, y).
        on_drag: ``on_drag(index, x, y, yaw)``, placed agent ``index``'s gizmo dragged to that
            frame0 pose (world frame).

    Attributes:
        layers: the scene layers of the open scenario (None before the first draw).
        keepers: the program keepers (``cobev_app.render.glb.keeper_glbs``), added once.
        editing: the placed agent being edited (its index in ``state.placed``: the one just
            added, clicked or chosen in the Edit tab), None: none. Only it has a gizmo; the
            other placed agents are drawn as every other box, without handles.
        gizmos: placed agent index -> its transform control (at most the one ``editing``).
        plan: the chosen plan last drawn ((T, 3) world poses, candidate), None before one.
        compared: the compare view's plans last drawn ((T, 3) world poses each; empty when
            it is off).
        played_last: the last played view ((view id, candidate), view, played view).
        shown_links: the supporters the last result linked (an edit's first window shows
            their shadows before the pipeline has decided again).
    """

    def __init__(
        self,
        client: viser.ClientHandle,
        session,
        on_select_at: Callable[[float, float], None],
        on_drag: Callable[[int, float, float, float], None],
    ) -> None:
        self.client = client
        self.session = session
        self.on_select_at = on_select_at
        self.on_drag = on_drag
        self.layers: Layers | None = None
        self.keepers: list[viser.GlbHandle] = []
        self.editing: int | None = None
        self.gizmos: dict[int, viser.TransformControlsHandle] = {}
        self.plan: tuple[np.ndarray, int] | None = None
        self.compared: tuple[np.ndarray, ...] = ()
        self.played_last: tuple | None = None
        self.shown_links: tuple[int, ...] = ()
        # Every material of the dashboard is unlit: the environment map lights nothing, yet
        # costs a software-WebGL frame about 17 ms of 150 (identical pixels without it).
        client.scene.configure_environment_map(None)
        client.scene.on_click()(self._on_click)  # anywhere on the canvas

    # ------------------------------------------------------------------ drawing
    def draw(self, view: FrameView, result, *, reset: bool, gizmos: bool, rays_all: bool,
             selected: int | None, plans=None) -> FrameView:
        """Draw ``view`` (the session's frame) and ``result`` (its pipeline result); returns
        the view as drawn, the ego on the chosen plan (:meth:`played`). Layers whose content
        did not change are not re-sent (``Layers.changed``).

        ``reset``: a new scenario (new layers, the map drawn); ``gizmos``: the placed agents
        may have changed (a time step leaves the gizmos as they are, unless the agent being
        edited changed); ``rays_all``: the rays
        and shadow of every sensor, not only of the ego and the supporters it links to;
        ``selected``: the agent labelled as selected; ``plans``: the compare view's two plans
        (``cobev_app.model.results.compared_plans``), None when it is off."""
        s = self.session
        view = self.played(view, result)
        show = set(view.sensors) if rays_all else {s.scenario0.ego, *result.links}
        self.shown_links = tuple(result.links)
        if reset or self.layers is None:
            self.reset_layers()
        draw.frame(self.layers, view, s, show, self._attached(view))
        draw.result(self.layers, result, s, view.t)
        draw.links(self.layers, view, result, s)
        draw.labels(self.layers, view, result, s, selected)
        draw.compare(self.layers, view, plans)
        self.compared = tuple(p.poses for p in plans) if plans else ()
        if gizmos or set(self.gizmos) != self._editable():
            self._sync_gizmos()
        self._sync_gizmo_boxes(view)
        return view

    def draw_scene_first(self, view: FrameView, rays_all: bool) -> None:
        """An edit's first window, sent before the pipeline runs: what the simulator alone
        decides (boxes, outlines, rays, the shadows of the ego and of the supporters linked so
        far, the gizmos). The forecasts, scores and plan follow when the pipeline is done (on
        2 CPU cores the CNN for the agents that see a dragged occluder takes most of the
        redraw; the shadow it casts need not wait for it)."""
        s = self.session
        view = self.played(view, None)
        show = set(view.sensors) if rays_all else {s.scenario0.ego, *self.shown_links}
        with self.client.atomic():
            draw.frame(self.layers, view, s, show, self._attached(view))
            self._sync_gizmos()
            self._sync_gizmo_boxes(view)
        self.client.flush()

    def played(self, view: FrameView, result) -> FrameView:
        """The view with the ego on the chosen plan in the planning window
        (:func:`cobev_app.model.state.played_view`); ``result`` None: the last plan drawn (an
        edit's first window, before the pipeline has decided again). One played view per
        (view, plan), so an unchanged frame is not re-sent."""
        if result is not None:
            best = int(result.ranking[0])
            self.plan = (result.candidates_world[best], best)
        plan = self.plan
        if view.t < 1 or plan is None:
            return view
        key = (id(view), plan[1])
        last = self.played_last
        if last is not None and last[0] == key and last[1] is view:
            return last[2]
        out = played_view(view, self.session.scenario0.ego, plan[0])
        self.played_last = (key, view, out)
        return out

    def forget_plan(self) -> None:
        """A new scenario: the last one's plan never plays here."""
        self.plan = self.played_last = None

    def _keep_programs(self) -> None:
        """The client's program keepers (``cobev_app.render.glb.keeper_glbs``), added once: they
        outlive every scenario's layers."""
        if self.keepers:
            return
        for name, data in keeper_glbs().items():
            self.keepers.append(self.client.scene.add_glb(
                f"/keep/{name}", data, cast_shadow=False, receive_shadow=False))

    def reset_layers(self) -> None:
        """New layers for the open scenario (the visibility of the last ones kept), the map
        drawn."""
        self._keep_programs()
        s = self.session
        visible = self.layers.visible if self.layers is not None else None
        if self.layers is not None:
            for h in list(self.layers.handles.values()):
                h.remove()
        xmin, ymin, xmax, ymax = s.roadmap.bounds
        origin = np.round([(xmin + xmax) / 2, (ymin + ymax) / 2])
        self.layers = Layers(self.client.scene, origin)
        if visible:
            self.layers.visible.update(visible)
        self.layers.draw_map(s.roadmap.boundaries)

    def _on_click(self, event) -> None:
        """A click on the canvas: the agent where the click's ray meets the boxes' top face is
        selected (nothing near: the selection is cleared)."""
        if event.ray_origin is None or event.ray_direction is None or self.layers is None:
            return
        o, d = np.asarray(event.ray_origin, float), np.asarray(event.ray_direction, float)
        if abs(d[2]) < 1e-9:
            return
        k = (BOX_HEIGHT_M - o[2]) / d[2]  # the boxes' top face
        hit = self.layers.origin + (o + k * d)[:2]
        self.on_select_at(float(hit[0]), float(hit[1]))

    # ------------------------------------------------------------------ gizmos
    def drop_gizmos(self) -> None:
        """Remove every gizmo (a new scenario, or a link that replaced the placed agents)."""
        for i in list(self.gizmos):
            self._drop_gizmo(i)

    def _editable(self) -> set[int]:
        """The placed agents that get a gizmo: the one being edited, when it still exists."""
        i = self.editing
        return {i} if i is not None and 0 <= i < len(self.session.state.placed) else set()

    def _attached(self, view) -> frozenset[int]:
        """Agent indices of the placed agents in the view that have a gizmo (the one being
        edited, ``_sync_gizmos``): its box rides on it."""
        n0 = self.session.base.num_agents
        return frozenset(n0 + i for i in self._editable()) & frozenset(view.agent_index.tolist())

    def _sync_gizmo_boxes(self, view) -> None:
        """Each placed agent's box at the view's time as a child of its gizmo, in the
        gizmo's frame: during a drag the browser moves it with the gizmo in the same frame,
        before the server has redrawn anything (the track moves rigidly with its frame0
        pose, ``Placed.moved``, so the box lands where the server will put it)."""
        s, layers = self.session, self.layers
        colors = draw.agent_colors(view, s)
        where = {int(a): k for k, a in enumerate(view.agent_index)}
        for i, g in self.gizmos.items():
            k = where.get(s.base.num_agents + i)
            data = None
            if k is not None:
                pose0 = s.state.placed[i].pose_at(s.scenario0.frame0)
                yaw0 = pose0[2]
                c, sn = np.cos(yaw0), np.sin(yaw0)
                d = layers.local(view.xy[k]) - layers.local(pose0[:2])
                rel = np.array([c * d[0] + sn * d[1], -sn * d[0] + c * d[1]])
                corners = box_corners(rel, np.array(view.yaw[k] - yaw0), view.length[k],
                                      view.width[k])
                z = BOX_HEIGHT_M - float(g.position[2])  # the boxes' top, in the gizmo frame
                tops = np.concatenate([corners, np.full((4, 1), z)], axis=-1)[None]
                data = quads_glb(tops, colors[k : k + 1])
            layers.attach(f"{g.name}/box", "agents", data)

    def _drop_gizmo(self, i: int) -> None:
        """Remove placed agent ``i``'s gizmo and the box riding on it."""
        g = self.gizmos.pop(i)
        if self.layers is not None and f"{g.name}/box" in self.layers.handles:
            self.layers.forget(f"{g.name}/box").remove()
        g.remove()

    def _sync_gizmos(self) -> None:
        """A transform control for the placed agent being edited (:attr:`editing`), at its
        frame0 pose; none for the others."""
        s = self.session
        placed = s.state.placed
        want = self._editable()
        for i in [i for i in self.gizmos if i not in want]:
            self._drop_gizmo(i)
        for i in sorted(want):
            pose = placed[i].pose_at(s.scenario0.frame0)
            pos = np.zeros(3)
            pos[:2] = self.layers.local(pose[:2])
            pos[2] = 2.0
            if i not in self.gizmos:
                g: viser.TransformControlsHandle = self.client.scene.add_transform_controls(
                    f"/edit/gizmo_{i}",
                    scale=4.0,
                    active_axes=(True, True, False),
                    disable_sliders=True,
                    depth_test=False,
                    position=pos,
                    wxyz=yaw_wxyz(pose[2]),
                )
                g.on_update(functools.partial(self._on_gizmo_event, i))
                self.gizmos[i] = g
            else:  # only when it differs: an echo would fight the user's drag
                g = self.gizmos[i]
                if not close(g.position, pos, 1e-4):
                    g.position = pos
                if not close(g.wxyz, yaw_wxyz(pose[2]), 1e-6):
                    g.wxyz = yaw_wxyz(pose[2])

    def _on_gizmo_event(self, index: int, event) -> None:
        g = event.target
        if event.phase == "start":
            self.session.begin_edit()
            return
        w, _, _, z = (float(v) for v in g.wxyz)
        x, y = self.layers.origin + np.asarray(g.position[:2], dtype=float)
        self.on_drag(index, float(x), float(y), 2.0 * np.arctan2(z, w))


#: A click farther than this from every agent's box selects nothing.
PICK_RADIUS_M = 2.0


def pick_agent(view, xy: np.ndarray) -> int | None:
    """The agent whose box (at the view's frame) contains ``xy`` (the smallest when boxes
    overlap), else the one whose centre is nearest within ``PICK_RADIUS_M``; None otherwise."""
    if len(view.agent_index) == 0:
        return None
    d = np.asarray(xy, dtype=float) - view.xy  # Shape: (K, 2)
    c, s = np.cos(view.yaw), np.sin(view.yaw)
    along, across = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    inside = (np.abs(along) <= view.length / 2) & (np.abs(across) <= view.width / 2)
    if inside.any():
        k = np.flatnonzero(inside)[np.argmin((view.length * view.width)[inside])]
        return int(view.agent_index[k])
    dist = np.hypot(d[:, 0], d[:, 1])
    k = int(np.argmin(dist))
    return int(view.agent_index[k]) if dist[k] <= PICK_RADIUS_M else None
