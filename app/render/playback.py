"""A standalone playback of a session's scenario: every frame of the window drawn into a private
viser server's scene while its serializer records, 10 Hz; returned as a ``.viser`` file or a
standalone HTML page."""

from __future__ import annotations

import socket

from cobev_app.model.export import export_name
from cobev_app.model.state import T_MAX, T_MIN
from cobev_app.render import draw
from cobev_app.render.layers import Layers


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def playback(session, fmt: str = "html") -> tuple[bytes, str]:
    """(bytes, file name) of a 10 Hz playback of the window, ``fmt`` ``html`` or ``viser``."""
    import viser

    if fmt not in ("html", "viser"):
        raise ValueError(f"playback format must be html or viser, got {fmt!r}")
    sc = session.scenario
    server = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    try:
        xmin, ymin, xmax, ymax = session.roadmap.bounds
        layers = Layers(server.scene, [round((xmin + xmax) / 2), round((ymin + ymax) / 2)])
        ego = session.base.state_at(sc.ego, sc.frame0)
        p = layers.local(ego[:2])
        server.initial_camera.position = (float(p[0]), float(p[1]) - 0.01, 90.0)
        server.initial_camera.look_at = (float(p[0]), float(p[1]), 0.0)
        server.initial_camera.up = (0.0, 1.0, 0.0)
        layers.draw_map(session.roadmap.boundaries)
        res = session.result()
        serializer = server.get_scene_serializer()
        for t in range(T_MIN, T_MAX + 1):
            draw.frame(layers, session.frame_view(t), session)
            draw.result(layers, res, session, t)
            serializer.insert_sleep(0.1)
        data = serializer.as_html().encode() if fmt == "html" else serializer.serialize()
    finally:
        server.stop()
    return data, f"{export_name(sc)}.{fmt}"
