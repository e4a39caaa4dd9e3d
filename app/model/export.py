"""Share what a session built: a zip data root (the standalone playback of the scenario is
:func:`cobev_app.render.playback.playback`).

- :func:`scenario_zip`: an INTERACTION v1.0 data root (the edited recording + the map) with
  ``augmentation.json`` (the added tracks) and ``scenario.json`` (the scenario, supporters,
  mode and added agents as the user left them); ``cobev serve --data X.zip`` (or the unzipped
  folder) reopens on that scenario with the same added agents (:mod:`cobev_app.model.reopen`).
  Every data-derived name (scene, recording, ego id, track ids in file names) is encoded
  (:func:`cobev.data.names.file_name`), every file is written inside the temporary folder
  (checked after resolving), and the zip's members are checked as ``--data X.zip`` checks them
  (no absolute or ``..`` names).
- :func:`commonroad_zip`: the window as CommonRoad XML with the 64 candidates as solutions
  (``cobev.export.commonroad.export_window_zip``, issue 22), the opened twin named as such while
  its occluder and pedestrian are as generated (:func:`applied_twin`); the download's name is
  cobev's encoded window stem, checked once more (:func:`safe_download_name`), and the zip's
  members are checked like every other zip; :func:`commonroad_status` says whether the
  ``[commonroad]`` extra is there (the button is disabled with the install command otherwise).
"""

from __future__ import annotations

import io
import json
import re
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from cobev.data import write_map, write_recording
from cobev.data.archive import check_members
from cobev.data.names import file_name, inside
from cobev.scenarios.augment import Augmentation
from cobev_app.model.edits import placed_from_augmentation
from cobev_app.model.reopen import SCENARIO_FORMAT, SCENARIO_VERSION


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
    left it (read back by :func:`cobev_app.model.reopen.read_pinned`)."""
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


#: What a download's file name may hold: what ``cobev.data.names.file_name`` emits, the ``+``
#: joining a CommonRoad window stem's parts and the ``.`` of its suffixes; never a leading dot.
_DOWNLOAD_NAME = re.compile(r"[A-Za-z0-9_%~+\-][A-Za-z0-9_.%~+\-]{0,199}")
#: The suffix of a CommonRoad export of a window whose placed agents are hand-made (or a twin's,
#: moved): cobev names only natural windows and twins, so the edited one gets its own name.
EDITED_SUFFIX = "+edited"


def safe_download_name(name: str) -> str:
    """``name`` when it is one safe file name (:data:`_DOWNLOAD_NAME`: no path, no control
    character, no leading dot, at most 200 characters); else a ValueError."""
    if not isinstance(name, str) or not _DOWNLOAD_NAME.fullmatch(name) or ".." in name:
        raise ValueError(f"refusing the download name {str(name)[:60]!r}")
    return name


def commonroad_status() -> tuple[bool, str]:
    """(the ``[commonroad]`` extra is installed, the button's hint: what it downloads, or the
    command that installs what it needs)."""
    from cobev.export.extras import INSTALL, missing_modules

    missing = missing_modules("commonroad")
    if not missing:
        return True, ("the window as CommonRoad XML (commonroad-io): map, agents, the ego's "
                      "planning problem, its 64 candidates as solutions")
    return False, (f"needs the optional [commonroad] extra (missing: {', '.join(missing)}); "
                   f"install it with: {INSTALL['commonroad']}")


def applied_twin(session):
    """The opened twin's augmentation while the session's placed agents are exactly its
    occluder and pedestrian (kinds, ids, sizes, frames and poses); None for a natural window,
    a twin whose agents were moved or removed, or hand-made ones."""
    e = session.entry
    twin = session.catalog.twin(e) if e is not None else None
    if twin is None:
        return None
    want, have = placed_from_augmentation(twin), session.state.placed
    same = len(want) == len(have) and all(
        a.kind == b.kind and a.track_id == b.track_id and tuple(a.size) == tuple(b.size)
        and np.array_equal(a.frames, b.frames) and np.array_equal(a.poses, b.poses)
        for a, b in zip(want, have, strict=True)
    )
    return twin if same else None


def commonroad_zip(session) -> tuple[bytes, str]:
    """(zip bytes, file name) of the session's window as CommonRoad XML
    (``cobev.export.commonroad.export_window_zip``): the recording with the placed agents, the
    supporters switched on; an unchanged twin as ``twin-<family>`` (the window ``cobev export
    commonroad --twin`` writes), any other placed agents as an edited window (the name ends in
    :data:`EDITED_SUFFIX`; the sidecar names the added agents when there is one of each kind).

    Raises:
        cobev.export.extras.MissingExtra: the ``[commonroad]`` extra is not installed.
        ValueError: the name or a member of the zip is refused.
    """
    from cobev.export.commonroad import export_window_zip

    twin = applied_twin(session)
    family, aug = "", None
    if twin is not None:
        family = session.entry.family or session.catalog.occluder
        aug = twin
    elif session.state.placed:
        merged = merged_augmentation(session)
        aug = merged if isinstance(merged, Augmentation) else None
    name, data = export_window_zip(session.recording, session.roadmap, session.scenario,
                                   family=family, augmentation=aug, seed=session.catalog.seed)
    if twin is None and session.state.placed:
        stem = name.removesuffix(".commonroad.zip")
        name = f"{stem}{EDITED_SUFFIX}.commonroad.zip"
    name = safe_download_name(name)
    check_members(zipfile.ZipFile(io.BytesIO(data)), Path(name))
    return data, name
