"""Augmentation from the dashboard: the "Generate adversarial augmentation" button runs the
constructive generator (``generate_augmentation``); when no placement fits, the user reads one
sentence saying why (``no_augmentation_sentence``), built from the constraint the generator's
error names, never the raw message, a dict or the name of a method."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import _hidden_pedestrian_tracks, _recording_from_tracks
from test_app_scene import TEST_SETTINGS, road_catalog

from cobev.data import LaneBoundary, Lanelet, RoadMap
from cobev.scenarios.augment import REQUIRED_CHECKS, AugmentationError
from cobev.scenarios.constructive import construct_augmentation
from cobev.scenarios.windows import WindowConfig, make_scenario
from cobev_app.model.edits import no_augmentation_sentence
from cobev_app.model.session import Session


def one_plain_sentence(text: str) -> None:
    assert text.startswith("No adversarial augmentation fits this scenario: ")
    assert text.endswith(".") and text.count(". ") == 0, text  # one sentence
    for internal in ("_", "{", "frame0", "on_generate", "Error", "check '"):
        assert internal not in text, (internal, text)


def test_a_stopped_ego_gets_its_speed_in_the_sentence():
    cat = road_catalog()
    s = Session(cat, TEST_SETTINGS)
    s.load(next(e for e in cat.entries() if e.ego_id == "4"))  # the parked truck
    with pytest.raises(AugmentationError) as err:
        s.generate_adversarial(0)
    assert err.value.constraint == "ego_too_slow"
    text = no_augmentation_sentence(err.value)
    one_plain_sentence(text)
    assert "drives 0.0 m/s at t = 0, below 2.0 m/s" in text and "no path ahead" in text


def test_no_room_on_the_road_names_the_test_that_left_nothing():
    """The story scene on a map whose only lanelet lies 200 m away: no truck is on the road."""
    rec = _recording_from_tracks(_hidden_pedestrian_tracks())
    xs = np.array([-40.0, 60.0])

    def line(y: float) -> np.ndarray:
        return np.stack([xs, np.full(2, y)], axis=1)

    far = RoadMap("FAR", (LaneBoundary("1", "curbstone", "low", line(200.0)),
                          LaneBoundary("2", "curbstone", "low", line(203.0))),
                  (Lanelet("10", "road", line(203.0), line(200.0)),))
    sc = make_scenario(rec, 30, rec.index_of("1"), WindowConfig(), 0)
    with pytest.raises(AugmentationError) as err:
        construct_augmentation(rec, far, sc)
    assert err.value.constraint == "geometry:drivable"
    n = err.value.numbers["placements"]
    assert n > 0
    text = no_augmentation_sentence(err.value)
    one_plain_sentence(text)
    assert text.endswith(f"none of the {n} placements tried keeps the truck on the road.")


@pytest.mark.parametrize("check", [*REQUIRED_CHECKS, "pedestrian_seen_by_supporter"])
def test_every_failed_check_reads_as_words(check):
    exc = AugmentationError("raw", f"check:{check}", placements=12, tried=5)
    text = no_augmentation_sentence(exc)
    one_plain_sentence(text)
    assert "12 placements fit geometrically" in text and "in all 5 tried" in text


@pytest.mark.parametrize("constraint", ["ego_leaves", "two_supporters", "geometry:hidden",
                                        "geometry:walking_speed", "geometry:clearance", None])
def test_other_constraints_and_unknown_errors_read_as_words(constraint):
    one_plain_sentence(no_augmentation_sentence(AugmentationError("raw", constraint,
                                                                  placements=3)))
    one_plain_sentence(no_augmentation_sentence(ValueError("track 7 of X/000 is not a vehicle")))
