"""Share what a session built: a zip data root, or a standalone playback of the scenario.

- :func:`scenario_zip`: an INTERACTION v1.0 data root (the edited recording + the map) with
  ``augmentation.json`` (the added tracks) and ``scenario.json`` (the scenario, supporters,
  mode and added agents as the user left them); ``cobev serve --data X.zip`` (or the unzipped
  folder) reopens on that scenario with the same added agents (:mod:`cobev_app.reopen`).
  Every data-derived name (scene, recording, ego id, track ids in file names) is encoded
  (:func:`cobev.data.names.file_name`), every file is written inside the temporary folder
  (checked after resolving), and the zip's members are checked as ``--data X.zip`` checks them
  (no absolute or ``..`` names).
- :func:`playback`: every frame of the window drawn into a private viser server's scene while its
  serializer records, 10 Hz; returned as a ``.viser`` file or a standalone HTML page.
"""

from __future__ import annotations

import io
import json
import socket
import tempfile
import zipfile
from pathlib import Path

from cobev.data import write_map, write_recording
from cobev.data.archive import check_members
from cobev.data.names import file_name, inside
from cobev.scenarios.augment import Augmentation
from cobev_app import draw
from cobev_app.layers import Layers
from cobev_app.reopen import SCENARIO_FORMAT, SCENARIO_VERSION
from cobev_app.session import T_MAX, T_MIN


def merged_augmentation(session) -> Augmentation | list[Augmentation] | None:
    """The placed agents as one augmentation when there is at most one of each kind."""
    placed = session.state.placed
    if not placed:
        return None
    occ = [p for p in placed if p.kind == "occluder"]
    ped = [p for p in placed if p.kind == "pedestrian"]
    if len(occ) > 1 or len(ped) > 1:
        return session.augmentations()
    sc = session.scenario0
    o, p = (occ[0] if occ else None), (ped[0] if ped else None)
    return Augmentation.manual(
        sc.ego_id,
        sc.frame0,
        occluder_frames=o.frames if o else None,
        occluder_poses=o.poses if o else None,
        pedestrian_frames=p.frames if p else None,
        pedestrian_poses=p.poses if p else None,
        occluder_size=o.size if o else (10.0, 2.5),
        occluder_id=o.track_id if o else "A1",
        pedestrian_id=p.track_id if p else "PA1",
        pedestrian_size_m=p.size[0] if p else 1.0,
    )


def scenario_zip(session) -> tuple[bytes, str]:
    """(zip bytes, file name) of the edited scenario as a data root."""
    sc = session.scenario
    rec = session.recording
    with tempfile.TemporaryDirectory(prefix="cobev-export-") as tmp:
        root = inside(tmp, export_name(sc))
        write_recording(rec, root)
        (root / "maps").mkdir(parents=True, exist_ok=True)
        write_map(session.roadmap, inside(root, "maps", f"{file_name(rec.scene)}.osm_xy"))
        aug = merged_augmentation(session)
        if isinstance(aug, list):
            text = json.dumps({"augmentations": [a.to_dict() for a in aug]}, indent=1)
        else:
            text = aug.to_json() if aug is not None else json.dumps({"augmentations": []})
        (root / "augmentation.json").write_text(text)
        (root / "scenario.json").write_text(json.dumps(scenario_meta(session), indent=1))
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
            for f in sorted(root.rglob("*")):
                if f.is_file() and not f.is_symlink():
                    zf.write(f, member_name(f, Path(tmp)))
        check_members(zipfile.ZipFile(io.BytesIO(buf.getvalue())), Path(f"{root.name}.zip"))
    return buf.getvalue(), f"{root.name}.zip"


def scenario_meta(session) -> dict:
    """``scenario.json``: what pins the exported root to the session's scenario as the user
    left it (read back by :func:`cobev_app.reopen.read_pinned`)."""
    sc, st = session.scenario, session.state
    return {
        "format": SCENARIO_FORMAT,
        "version": SCENARIO_VERSION,
        "scene": sc.scene,
        "recording": sc.recording,
        "frame0": int(sc.frame0),
        "ego_id": sc.ego_id,
        "comm_ids": list(sc.comm_ids),
        "mode": st.mode,
        "selection": st.selection,
        "extraction": st.extraction,
        "t": int(session.t),
        "placed": [{"track_id": p.track_id, "kind": p.kind, "origin": p.origin}
                   for p in st.placed],
    }


def export_name(sc) -> str:
    """The exported root's folder (and zip) name: scene, recording, frame and ego id, each
    encoded (data, never a path)."""
    return "_".join((file_name(sc.scene), file_name(sc.recording), f"f{int(sc.frame0)}",
                     f"ego{file_name(sc.ego_id)}"))


def member_name(path: Path, tmp: Path) -> str:
    """A zip member name for ``path``: relative to ``tmp``, refused if it lies outside."""
    rel = inside(tmp, str(path.relative_to(tmp))).resolve().relative_to(Path(tmp).resolve())
    return rel.as_posix()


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
