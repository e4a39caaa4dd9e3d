"""Shared test fixtures."""

from __future__ import annotations

from pathlib import Path

import pytest

#: Real INTERACTION files, read in place (never copied into the repository).
INTERACTION_ROOT = Path(__file__).resolve().parents[1].parent / "shared" / "interaction"


@pytest.fixture(scope="session")
def interaction_root() -> Path:
    """``../shared/interaction`` (holds ``DR-v1_0/`` and ``v1_2/``); skips the test if absent."""
    if not INTERACTION_ROOT.is_dir():
        pytest.skip(f"real INTERACTION files not found at {INTERACTION_ROOT}")
    return INTERACTION_ROOT


def _recording_from_tracks(tracks, scene: str = "HAND", name: str = "000"):
    """A Recording from hand-written tracks.

    Each track is a dict with ``id``, ``type``, ``length``, ``width``, ``frames`` (F,) and
    ``state`` (F, 5) = (x, y, yaw, vx, vy); pedestrians are types starting with ``pedestrian``.
    """
    import numpy as np

    from cobev.data.recording import Recording

    frames = np.concatenate([np.asarray(t["frames"]) for t in tracks])
    agent = np.concatenate([np.full(len(t["frames"]), i) for i, t in enumerate(tracks)])
    state = np.concatenate([np.asarray(t["state"], dtype=float).reshape(-1, 5) for t in tracks])
    return Recording.from_rows(
        scene, name, [t["id"] for t in tracks], [t["type"] for t in tracks],
        [t["length"] for t in tracks], [t["width"] for t in tracks],
        [t["type"].startswith("pedestrian") for t in tracks], frames, agent, state,
    )


@pytest.fixture
def make_recording():
    """Factory ``make_recording(tracks, scene="HAND", name="000") -> Recording`` (see
    ``_recording_from_tracks``) for hand-built scenarios."""
    return _recording_from_tracks


def _hidden_pedestrian_tracks(truck: bool = True, supporter: bool = True):
    """Frames 1..60 at 10 Hz. Ego "1" (4.5 x 2.0 m) drives east along y = 0 at 10 m/s and is at
    (0, 0) at frame 30; a parked truck "2" (10 x 2.5 m) at (6, 3) hides pedestrian "P1", who
    stands at (12.5, 2.6) until frame 30 and then walks south at 2.5 m/s into the ego's lane; a
    parked car "3" at (14, 8) facing south sees the pedestrian past the truck's front."""
    import numpy as np

    f = np.arange(1, 61)
    t = (f - 30) * 0.1
    ego = np.stack([10.0 * t, 0 * t, 0 * t, 10 + 0 * t, 0 * t], axis=1)
    py = np.where(t <= 0, 2.6, 2.6 - 2.5 * t)
    pvy = np.where(t <= 0, 0.0, -2.5)
    ped = np.stack([12.5 + 0 * t, py, np.full_like(t, -np.pi / 2), 0 * t, pvy], axis=1)
    tracks = [
        {"id": "1", "type": "car", "length": 4.5, "width": 2.0, "frames": f, "state": ego},
        {"id": "P1", "type": "pedestrian/bicycle", "length": 1.0, "width": 1.0, "frames": f,
         "state": ped},
    ]
    if truck:
        tracks.append({"id": "2", "type": "truck", "length": 10.0, "width": 2.5, "frames": f,
                       "state": np.tile([6.0, 3.0, 0.0, 0.0, 0.0], (len(f), 1))})
    if supporter:
        tracks.append({"id": "3", "type": "car", "length": 4.5, "width": 2.0, "frames": f,
                       "state": np.tile([14.0, 8.0, -np.pi / 2, 0.0, 0.0], (len(f), 1))})
    return tracks


@pytest.fixture
def hidden_pedestrian():
    """Factory ``hidden_pedestrian(truck=True, supporter=True) -> Recording``: a pedestrian fully
    hidden behind a parked truck steps into the ego's path (see ``_hidden_pedestrian_tracks``)."""
    def build(truck: bool = True, supporter: bool = True):
        return _recording_from_tracks(_hidden_pedestrian_tracks(truck, supporter))

    return build


#: The access token of the ``guarded`` dashboard.
TOKEN = "s3cret-token-for-tests"


@pytest.fixture()
def client_app(dash):
    """One connected client and its app, on ego 1's scenario (the requesting module's ``dash``
    fixture: a dashboard on ``test_app_scene.road_catalog``)."""
    from test_app_scene import ego_entry

    from cobev_app.testing.headless import HeadlessClient

    before = set(dash.apps)
    c = HeadlessClient(dash.port)
    app = dash.wait_for_new_app(before)
    app.on_load(ego_entry(dash.catalog))
    yield c, app
    c.close()


@pytest.fixture(scope="module")
def guarded():
    """A dashboard on the road catalog behind the door with :data:`TOKEN` (no GUI)."""
    from test_app_scene import TEST_SETTINGS, free_port, road_catalog

    from cobev_app.server import Dashboard

    d = Dashboard(road_catalog(), port=free_port(), settings=TEST_SETTINGS, build_gui=False,
                  token=TOKEN)
    yield d
    d.stop()
