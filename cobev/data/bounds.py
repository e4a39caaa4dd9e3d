"""Bounds on the values a track file may hold, and the track continuity check.

Every limit is far outside what real traffic recordings hold (measured on the 18 real v1.0
recordings under ../shared/interaction: frames 1..3272, speeds <= 17.8 m/s, steps <= 1.8 m per
frame, boxes 1.0-12.2 m by 1.0-3.1 m), and tight enough that nothing downstream allocates memory
in proportion to a value read from a file: the per-frame index of a recording is at most
``max_span_frames + 2`` entries, a box is at most ``max_length_m`` long.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cobev.data import names
from cobev.data.errors import DataError


@dataclass(frozen=True)
class Limits:
    """What a track file may hold (each violation is a :class:`DataError` naming line and column).

    Attributes:
        max_frame: largest ``frame_id`` (frames are >= 0; 10^8 frames = 116 days at 10 Hz).
        max_span_frames: most frames between a recording's first and last frame (24 h at 10 Hz).
        max_abs_xy_m: largest ``|x|``, ``|y|`` in metres (dataset maps sit near (1000, 1000)).
        max_abs_speed_mps: largest ``|vx|``, ``|vy|``.
        max_abs_yaw_rad: largest ``|psi_rad|`` (the dataset holds [-pi, pi]).
        max_length_m: longest vehicle box.
        max_width_m: widest vehicle box.
        max_step_m: largest move of one track between consecutive frames (100 m/s at 10 Hz).
        max_case_id: largest v1.2 ``case_id`` (case ids are integers >= 0).
        max_track_id_chars: longest ``track_id``.
    """

    max_frame: int = 100_000_000
    max_span_frames: int = 864_000
    max_abs_xy_m: float = 1.0e6
    max_abs_speed_mps: float = 100.0
    max_abs_yaw_rad: float = 2.0 * np.pi
    max_length_m: float = 50.0
    max_width_m: float = 10.0
    max_step_m: float = 10.0
    max_case_id: int = 1_000_000_000
    max_track_id_chars: int = 64


LIMITS = Limits()


def check_range(
    values: np.ndarray, lines: np.ndarray, path, column: str, low: float, high: float,
    what: str,
) -> None:
    """Raise naming the first value of ``column`` outside ``[low, high]`` (NaN is skipped)."""
    bad = (values < low) | (values > high)
    if bad.any():
        i = int(np.argmax(bad))
        raise DataError(f"{values[i]:g} is outside the accepted range {low:g}..{high:g} ({what})",
                        path, int(lines[i]), column)


def check_track_ids(ids: np.ndarray, lines: np.ndarray, path, limits: Limits = LIMITS) -> None:
    """Track ids must be 1 to ``max_track_id_chars`` characters of :data:`names.ID_CHARS`
    (:func:`cobev.data.names.id_problem`): no markup, no path, no control character."""
    n = limits.max_track_id_chars
    for i, t in enumerate(ids.tolist()):
        problem = "is longer than {n} characters" if len(t) > n else names.id_problem(t)
        if problem is not None:
            raise DataError(f"track id {names.shown_id(t)} {problem.format(n=n)}", path,
                            int(lines[i]), "track_id")


def check_continuity(
    track: np.ndarray, agent: np.ndarray, frame: np.ndarray, xy: np.ndarray, lines: np.ndarray,
    rows: np.ndarray, path_of, limits: Limits = LIMITS,
) -> None:
    """Every track's frames are consecutive (no gaps) and it moves at most ``max_step_m`` per frame.

    Args:
        track: (N,) str track id per file row; agent, frame: (N,) int; xy: (N, 2); lines: (N,).
        rows: (N,) file-row order sorted by (agent, frame), duplicates already refused.
        path_of: file row -> the file it came from (for the error message).
    """
    a_s, f_s = agent[rows], frame[rows]
    same = np.diff(a_s) == 0
    gap = same & (np.diff(f_s) != 1)
    if gap.any():
        j = int(np.argmax(gap))
        raise DataError(
            f"track {str(track[rows[j]])!r} has a gap: frame {int(f_s[j])} is followed by frame "
            f"{int(f_s[j + 1])} (a track's frames must be consecutive)",
            path_of(int(rows[j + 1])), int(lines[rows[j + 1]]), "frame_id",
        )
    step = np.hypot(*np.diff(xy[rows], axis=0).T)
    jump = same & (step > limits.max_step_m)
    if jump.any():
        j = int(np.argmax(jump))
        raise DataError(
            f"track {str(track[rows[j]])!r} moves {step[j]:g} m between frames {int(f_s[j])} and "
            f"{int(f_s[j + 1])} (more than {limits.max_step_m:g} m in one frame)",
            path_of(int(rows[j + 1])), int(lines[rows[j + 1]]), "x",
        )
