"""The on-canvas legend: every colour the scene uses, built from the same constants the layers
draw with (:mod:`cobev_app.render.style`), so the legend cannot drift from the picture."""

from __future__ import annotations

from html import escape

from cobev_app.render.style import (
    CHOSEN_COLOR,
    COLLIDE_COLOR,
    COMM_PALETTE,
    COMPARE_COLOR,
    FORECAST_OCCUPIED_RGBA,
    FORECAST_SHADOW_ALPHA,
    LANE_STYLE,
    RECORDED_EGO_COLOR,
    ROLE_COLORS,
    SCORE_RAMP,
    SDF_ALPHA,
    SHADOW_ALPHA,
    SHADOW_EGO_RGBA,
    TOPK_COLOR,
    UNSEEN_COLOR,
    sdf_range,
)

_ROLE_TEXT = (
    ("ego", "ego (the car that plans)"),
    ("idle", "supporter (could talk), switched off"),
    ("other", "other vehicle"),
    ("pedestrian", "pedestrian"),
    ("added", "added occluder / pedestrian"),
)


def css(rgb, alpha: float = 1.0) -> str:
    """``rgba(...)`` of an RGB(A) tuple (an A channel in 0..255 wins over ``alpha``)."""
    r, g, b = rgb[:3]
    a = rgb[3] / 255 if len(rgb) == 4 else alpha
    return f"rgba({r},{g},{b},{a:.2f})"


def swatch(rgb, label: str, kind: str = "box", alpha: float = 1.0) -> str:
    """One legend row: a coloured box, line or ring, then its meaning."""
    c = css(rgb, alpha)
    if kind == "line":
        mark = f"display:inline-block;width:18px;height:0;border-top:3px solid {c}"
    elif kind == "ring":
        mark = f"display:inline-block;width:12px;height:8px;border:2px solid {c}"
    else:
        mark = f"display:inline-block;width:14px;height:10px;background:{c};border:1px solid #888"
    return (
        f'<div style="white-space:nowrap"><span style="{mark};margin-right:6px;'
        f'vertical-align:middle"></span>{escape(label)}</div>'
    )


def ramp(colors, left: str, right: str, ticks: str = "") -> str:
    """A horizontal colour ramp with its two ends named."""
    stops = ", ".join(css(c) for c in colors)
    return (
        f'<div style="height:10px;background:linear-gradient(to right, {stops});'
        f'border:1px solid #888;margin-top:2px"></div>'
        f'<div style="display:flex;justify-content:space-between;font-size:11px">'
        f"<span>{escape(left)}</span><span>{escape(ticks)}</span><span>{escape(right)}</span></div>"
    )


def legend_html(
    supporters: list[tuple],
    visible: dict[str, bool],
    d_max_m: float,
) -> str:
    """The legend for the scene as drawn.

    Args:
        supporters: (track id, linked[, colour slot]) of each communicator switched on; the
            slot (``Session.color_slot``, 1 = the palette's first colour) defaults to the
            position in the list.
        visible: layer name -> shown (rows of hidden layers are left out).
        d_max_m: SDF clip (the SDF scale's right end).
    """
    h = ['<div style="font-size:12px;line-height:1.35">']
    h.append("<b>Agents</b>")
    h.append(swatch(ROLE_COLORS["ego"], _ROLE_TEXT[0][1] + "; after t = 0 it drives the chosen plan"))
    h.append(swatch(RECORDED_EGO_COLOR, "after t = 0: the ego's recorded box (what the driver did)"))
    for i, (tid, linked, *slot) in enumerate(supporters):
        state = "link (the ego receives its scores)" if linked else "supporter, not linked"
        k = (slot[0] - 1) if slot else i
        h.append(swatch(COMM_PALETTE[k % len(COMM_PALETTE)], f"{tid}: {state}"))
    for role, text in _ROLE_TEXT[1:]:
        h.append(swatch(ROLE_COLORS[role], text))
    h.append(swatch(UNSEEN_COLOR, "ring: never seen by the ego (3 s observed)", "ring"))
    if visible.get("links", True) and any(sup[1] for sup in supporters):
        h.append(swatch(COMM_PALETTE[0], "line ego - supporter: a link", "line"))
    if visible.get("shadow", True) or visible.get("rays", True):
        h.append("<b>Sensing</b>")
        h.append(swatch(SHADOW_EGO_RGBA, "ego's shadow: occluded, in lidar range"))
        if supporters:
            h.append(
                swatch(
                    (*COMM_PALETTE[0], SHADOW_ALPHA * 3), "a supporter's shadow (its colour)"
                )
            )
        h.append(swatch((200, 200, 220), "lidar rays (every 12th, faded)", "line"))
    if visible.get("forecast", False):
        h.append("<b>Forecast (CNN, Eq. 1-3)</b>")
        h.append(swatch(FORECAST_OCCUPIED_RGBA, "predicted OCCUPIED"))
        h.append(
            swatch((*ROLE_COLORS["ego"], FORECAST_SHADOW_ALPHA), "predicted SHADOW (agent colour)")
        )
    if visible.get("sdf", False):
        lo, hi = sdf_range(d_max_m)
        h.append("<b>Costmap: signed distance to OCCUPIED (Eq. 4)</b>")
        h.append(ramp(((255, 0, 60, SDF_ALPHA), (0, 200, 60, SDF_ALPHA)), f"{lo:.1f} m",
                      f"{hi:.1f} m (clip)", "0 m = obstacle edge"))
    if visible.get("candidates", True):
        h.append("<b>64 candidate plans, by fused score</b>")
        h.append(ramp(SCORE_RAMP, "worst", "best", "rank"))
        h.append(swatch(TOPK_COLOR, "dark outline: the 10 best", "line"))
        h.append(swatch(COLLIDE_COLOR, "red X at the end: collides (ground truth; the 10 best "
                                       "only)", "line"))
    if visible.get("plan", True):
        h.append(swatch(CHOSEN_COLOR, "thick blue: the chosen plan", "line"))
    if visible.get("compare", False):
        h.append("<b>Compare view</b>")
        h.append(swatch(CHOSEN_COLOR, "blue: the chosen plan of the mode on screen", "line"))
        h.append(swatch(COMPARE_COLOR, "orange: the second mode's chosen plan (its box "
                                       "outlined after t = 0)", "line"))
    if visible.get("map", True):
        h.append("<b>Map</b>")
        for way in ("curbstone", "line_thin", "stop_line", "pedestrian_marking", "virtual"):
            color, _ = LANE_STYLE[way]
            h.append(swatch(color, way.replace("_", " "), "line"))
    h.append("</div>")
    return "".join(h)
