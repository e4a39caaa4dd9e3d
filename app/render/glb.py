"""Unlit glTF 2.0 binaries (GLB) for the layers the browser fills the most.

With software WebGL every covered pixel costs, and viser's own node types are dear where they
cover much: an image node is always transparent *and* double-sided (three.js then draws it in two
passes, back faces then front faces, each sampling the texture); meshes are always lit (the
physically based shader with the environment map, per pixel); and lines are screen-space quads
whose fragment shader works out caps and widths. Measured per frame on the opening scene (headless
Chromium, SwiftShader, 1400 x 900): the shadow image 87 ms, the rays 32 ms, the agent boxes 22 ms,
of about 180.

A GLB scene node reaches three.js through its glTF loader, which honours what viser's API does
not expose: ``KHR_materials_unlit`` (a flat colour per vertex, no lighting), single-sided faces,
and line primitives (plain one-pixel GL lines). So the shadow and forecast rasters become the
rectangles of equal cells (:func:`cell_rects`), one flat-coloured quad each; the rays one line
primitive; the boxes flat quads.

Colours: the canvas tone-maps every material that does not opt out (three.js ACES filmic, the
react-three-fiber default; viser's image nodes opt out, glTF materials cannot), so vertex colours
are given through the inverse of that curve (:func:`tone_unmap`) and land on screen as the sRGB
bytes asked for, as an image node's texels do.
"""

from __future__ import annotations

import json
import struct

import numpy as np

#: glTF primitive modes.
LINES, TRIANGLES = 1, 4

# three.js ACESFilmicToneMapping (src/renderers/shaders/ShaderChunk/tonemapping_pars_fragment):
# colour * exposure / 0.6, then ACESInputMat, the RRT + ODT fit per channel, ACESOutputMat.
# Written here as row-major matrices acting on column vectors.
_ACES_IN = np.array(
    [[0.59719, 0.35458, 0.04823], [0.07600, 0.90834, 0.01566], [0.02840, 0.13383, 0.83777]]
)
_ACES_OUT = np.array(
    [[1.60475, -0.53108, -0.07367], [-0.10208, 1.10813, -0.00605], [-0.00327, -0.07276, 1.07602]]
)


def aces_filmic(linear: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """three.js's ACES filmic tone mapping of linear RGB (..., 3), clamped to [0, 1]."""
    v = np.asarray(linear, dtype=np.float64) * (exposure / 0.6) @ _ACES_IN.T
    a = v * (v + 0.0245786) - 0.000090537
    b = v * (0.983729 * v + 0.4329510) + 0.238081
    return np.clip((a / b) @ _ACES_OUT.T, 0.0, 1.0)


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB transfer function, inverted (values in [0, 1])."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def tone_unmap(rgb: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """Linear RGB (..., 3) float32 that :func:`aces_filmic` maps to the sRGB bytes ``rgb``.

    The fit's per-channel curve is a ratio of quadratics, so each channel is the positive root
    of one quadratic. Saturated colours need components below zero before the input matrix
    (three.js passes vertex colours through unclamped); targets above what the curve reaches
    (brighter than about 254.5 per channel after the output matrix) are clamped to it."""
    target = srgb_to_linear(np.asarray(rgb, dtype=np.float64) / 255.0)
    y = np.clip(target @ np.linalg.inv(_ACES_OUT).T, 1e-6, 1.0)
    a, b, c = 1.0 - 0.983729 * y, 0.0245786 - 0.4329510 * y, -(0.000090537 + 0.238081 * y)
    v = (-b + np.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return (v @ np.linalg.inv(_ACES_IN).T * (0.6 / exposure)).astype(np.float32)


def cell_rects(img: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The rectangles of equal, not fully transparent pixels of an RGBA image.

    Each row is cut into runs of equal pixels; a run continues the rectangle of the row above
    when that row has a run with the same columns and colour. Every pixel with alpha > 0 lies
    in exactly one rectangle.

    Args:
        img: (H, W, 4) uint8.

    Returns:
        (rects, rgba): (N, 4) int64 ``[col0, row0, col1, row1]`` (half-open: columns col0 ..
        col1 - 1, rows row0 .. row1 - 1) and their (N, 4) uint8 colours, in row-major order of
        their top-left pixels.
    """
    img = np.ascontiguousarray(img, dtype=np.uint8)
    if img.ndim != 3 or img.shape[2] != 4:
        raise ValueError(f"cell_rects needs an (H, W, 4) RGBA image, got shape {img.shape}")
    h, w = img.shape[:2]
    key = img.view(np.uint32).reshape(h, w)
    start = np.ones((h, w), dtype=bool)
    start[:, 1:] = key[:, 1:] != key[:, :-1]
    rows, c0 = np.nonzero(start)  # Shape: (R,) each, row-major
    nxt = np.append(c0[1:], w)
    c1 = np.where(np.append(rows[1:], h) == rows, nxt, w)  # a run ends where the next begins
    val = key[rows, c0]
    keep = img[rows, c0, 3] > 0
    rows, c0, c1, val = rows[keep], c0[keep], c1[keep], val[keep]
    if len(rows) == 0:
        return np.zeros((0, 4), np.int64), np.zeros((0, 4), np.uint8)
    # Vertical merge: sorted by (columns, colour, row), a run continues the previous one when
    # everything but the row matches and it is the next row.
    order = np.lexsort((rows, val, c1, c0))
    r, a, b, v = rows[order], c0[order], c1[order], val[order]
    cont = np.zeros(len(r), dtype=bool)
    cont[1:] = (a[1:] == a[:-1]) & (b[1:] == b[:-1]) & (v[1:] == v[:-1]) & (r[1:] == r[:-1] + 1)
    first = ~cont
    group = np.cumsum(first) - 1
    top = r[first]
    bottom = np.zeros(int(group[-1]) + 1, dtype=np.int64)
    np.maximum.at(bottom, group, r + 1)
    rects = np.stack([a[first], top, b[first], bottom], axis=1).astype(np.int64)
    colours = v[first].view(np.uint8).reshape(-1, 4)
    back = np.lexsort((rects[:, 0], rects[:, 1]))
    return rects[back], colours[back].copy()


def glb_bytes(
    positions: np.ndarray,
    colors: np.ndarray,
    indices: np.ndarray | None = None,
    mode: int = TRIANGLES,
    blend: bool = False,
) -> bytes:
    """A GLB of one primitive with per-vertex colours and an unlit, single-sided material.

    Args:
        positions: (V, 3) float, the node's local frame (viser's: z up; the faces of
            ``TRIANGLES`` must wind counter-clockwise seen from where they are to be seen).
        colors: (V, 4) float linear RGBA (:func:`tone_unmap` for the RGB, alpha as drawn).
        indices: (I,) vertex indices, or None to draw the vertices in order.
        mode: :data:`TRIANGLES` or :data:`LINES`.
        blend: alpha-blend (``alphaMode`` BLEND) instead of opaque.
    """
    pos = np.ascontiguousarray(positions, dtype=np.float32).reshape(-1, 3)
    col = np.ascontiguousarray(colors, dtype=np.float32).reshape(-1, 4)
    if len(pos) == 0 or len(col) != len(pos):
        raise ValueError(f"glb_bytes needs V > 0 positions and as many colours: {pos.shape}, "
                         f"{col.shape}")
    blobs = [pos.tobytes(), col.tobytes()]
    views = [{"buffer": 0, "byteLength": len(blobs[0]), "target": 34962},
             {"buffer": 0, "byteLength": len(blobs[1]), "target": 34962}]
    accessors = [
        {"bufferView": 0, "componentType": 5126, "count": len(pos), "type": "VEC3",
         "min": pos.min(axis=0).tolist(), "max": pos.max(axis=0).tolist()},
        {"bufferView": 1, "componentType": 5126, "count": len(col), "type": "VEC4"},
    ]
    primitive = {"attributes": {"POSITION": 0, "COLOR_0": 1}, "material": 0, "mode": int(mode)}
    if indices is not None:
        idx = np.asarray(indices).reshape(-1)
        if idx.size and (idx.min() < 0 or idx.max() >= len(pos)):
            raise ValueError(f"glb_bytes: an index lies outside the {len(pos)} vertices")
        wide = len(pos) > 65535
        idx = np.ascontiguousarray(idx, dtype=np.uint32 if wide else np.uint16)
        blobs.append(idx.tobytes() + b"\0" * (-idx.nbytes % 4))
        views.append({"buffer": 0, "byteLength": idx.nbytes, "target": 34963})
        accessors.append({"bufferView": 2, "componentType": 5125 if wide else 5123,
                          "count": int(idx.size), "type": "SCALAR"})
        primitive["indices"] = 2
    offset = 0
    for view, blob in zip(views, blobs, strict=True):
        view["byteOffset"] = offset
        offset += len(blob)
    binary = b"".join(blobs)
    doc = {
        "asset": {"version": "2.0", "generator": "cobev_app.render.glb"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [primitive]}],
        "materials": [{
            "pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0],
                                     "metallicFactor": 0.0, "roughnessFactor": 1.0},
            "alphaMode": "BLEND" if blend else "OPAQUE",
            "doubleSided": False,
            "extensions": {"KHR_materials_unlit": {}},
        }],
        "buffers": [{"byteLength": len(binary)}],
        "bufferViews": views,
        "accessors": accessors,
    }
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    binary += b"\0" * (-len(binary) % 4)
    body = (struct.pack("<II", len(text), 0x4E4F534A) + text
            + struct.pack("<II", len(binary), 0x004E4942) + binary)
    return struct.pack("<III", 0x46546C67, 2, 12 + len(body)) + body


def read_glb(data: bytes) -> tuple[dict, bytes]:
    """(JSON document, binary chunk) of a GLB; raises ValueError on anything malformed."""
    if len(data) < 20:
        raise ValueError("not a GLB: shorter than its header")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != 0x46546C67 or version != 2 or length != len(data):
        raise ValueError(f"not a GLB 2.0 file (magic {magic:#x}, version {version}, "
                         f"length {length} of {len(data)} bytes)")
    n, kind = struct.unpack_from("<II", data, 12)
    if kind != 0x4E4F534A:
        raise ValueError("GLB: the first chunk is not JSON")
    doc = json.loads(data[20 : 20 + n])
    rest = 20 + n
    binary = b""
    if rest < len(data):
        m, kind = struct.unpack_from("<II", data, rest)
        if kind != 0x004E4942:
            raise ValueError("GLB: the second chunk is not BIN")
        binary = data[rest + 8 : rest + 8 + m]
    return doc, binary


def accessor(doc: dict, binary: bytes, index: int) -> np.ndarray:
    """The values of accessor ``index`` of a GLB read by :func:`read_glb`."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    dtype = {5126: np.float32, 5125: np.uint32, 5123: np.uint16}[acc["componentType"]]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc["type"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    out = np.frombuffer(binary, dtype=dtype, count=acc["count"] * width, offset=start)
    return out.reshape(-1, width) if width > 1 else out


def raster_glb(img: np.ndarray, width_m: float, height_m: float) -> bytes | None:
    """An RGBA raster as flat-coloured quads, centred on the node's origin, row 0 at +y and
    column 0 at -x (as ``Layers.draw_rasters`` places an image); None when fully transparent.

    Args:
        img: (H, W, 4) uint8.
        width_m, height_m: the raster's size along x and y.
    """
    rects, rgba = cell_rects(img)
    if len(rects) == 0:
        return None
    h, w = img.shape[:2]
    x = rects[:, [0, 2]] * (width_m / w) - width_m / 2  # Shape: (N, 2) left, right
    y = height_m / 2 - rects[:, [1, 3]] * (height_m / h)  # Shape: (N, 2) top, bottom
    n = len(rects)
    pos = np.zeros((n, 4, 3), np.float32)  # bottom-left, bottom-right, top-right, top-left
    pos[:, :, 0] = x[:, [0, 1, 1, 0]]
    pos[:, :, 1] = y[:, [1, 1, 0, 0]]
    col = np.empty((n, 4, 4), np.float32)
    col[:, :, :3] = tone_unmap(rgba[:, :3])[:, None]
    col[:, :, 3] = (rgba[:, 3] / 255.0)[:, None]
    quads = (np.arange(n)[:, None] * 4 + np.array([0, 1, 2, 0, 2, 3])).reshape(-1)
    return glb_bytes(pos.reshape(-1, 3), col.reshape(-1, 4), quads, TRIANGLES, blend=True)


def segments_glb(segments: np.ndarray, colors: np.ndarray) -> bytes | None:
    """(N, 2, 3) segments and their (N, 3) uint8 colours as one line primitive (one-pixel GL
    lines, opaque); None when there are none."""
    segs = np.asarray(segments, dtype=np.float32).reshape(-1, 2, 3)
    if len(segs) == 0:
        return None
    col = np.ones((len(segs), 2, 4), np.float32)
    col[:, :, :3] = tone_unmap(np.asarray(colors).reshape(-1, 3))[:, None]
    return glb_bytes(segs.reshape(-1, 3), col.reshape(-1, 4), None, LINES)


def quads_glb(corners: np.ndarray, colors: np.ndarray) -> bytes | None:
    """(N, 4, 3) quads (corners counter-clockwise seen from +z) and their (N, 3) uint8 colours
    as opaque flat-coloured faces; None when there are none."""
    quads = np.asarray(corners, dtype=np.float32).reshape(-1, 4, 3)
    if len(quads) == 0:
        return None
    n = len(quads)
    col = np.ones((n, 4, 4), np.float32)
    col[:, :, :3] = tone_unmap(np.asarray(colors).reshape(-1, 3))[:, None]
    idx = (np.arange(n)[:, None] * 4 + np.array([0, 1, 2, 0, 2, 3])).reshape(-1)
    return glb_bytes(quads.reshape(-1, 3), col.reshape(-1, 4), idx, TRIANGLES)


#: Half-extent (metres) of the degenerate primitives of :func:`keeper_glbs`: their bounding
#: sphere meets any view of a scenario, so three.js draws them (and keeps their programs).
KEEPER_EXTENT_M = 1.0e5


def keeper_glbs() -> dict[str, bytes]:
    """One GLB per material variant the writers here produce (triangles and lines, opaque and
    blended), each a degenerate primitive that covers no pixel: a zero-area triangle whose
    corners lie on one line ``KEEPER_EXTENT_M`` either side of the origin, a zero-length line.

    three.js frees a shader program once no material uses it: when an update replaces the only
    node of a variant (the shadow is the one blended mesh), the glTF loader's new material then
    compiles and links it again, which on software WebGL delays the frame that shows the
    update. A node of each variant that stays for the client's life keeps every program alive.
    """
    e = KEEPER_EXTENT_M
    tri = np.array([[-e, 0.0, 0.0], [e, 0.0, 0.0], [0.0, 0.0, 0.0]])
    line = np.zeros((2, 3))
    out = {}
    for name, pos, mode in (("triangles", tri, TRIANGLES), ("lines", line, LINES)):
        col = np.ones((len(pos), 4))
        out[f"{name}-opaque"] = glb_bytes(pos, col, None, mode)
        out[f"{name}-blend"] = glb_bytes(pos, col * 0.5, None, mode, blend=True)
    return out


def ribbon_quads(segments: np.ndarray, width: np.ndarray | float) -> np.ndarray:
    """(N, 4, 3) flat quads drawing (N, 2, 3) segments as ribbons ``width`` wide (scalar or
    (N,)), each end extended by half the width (square caps: consecutive segments of a
    polyline overlap at their joint instead of leaving a notch); corners counter-clockwise
    seen from +z, at each segment's start height. A zero-length segment is a square."""
    segs = np.asarray(segments, dtype=np.float64).reshape(-1, 2, 3)
    half = np.broadcast_to(np.asarray(width, dtype=np.float64), (len(segs),))[:, None] / 2
    d = segs[:, 1, :2] - segs[:, 0, :2]
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.where(norm > 1e-9, d / np.maximum(norm, 1e-9), [1.0, 0.0])
    left = np.stack([-u[:, 1], u[:, 0]], axis=1) * half
    a, b = segs[:, 0, :2] - u * half, segs[:, 1, :2] + u * half
    quads = np.empty((len(segs), 4, 3))
    quads[:, :, :2] = np.stack([a - left, b - left, b + left, a + left], axis=1)
    quads[:, :, 2] = segs[:, :1, 2]
    return quads
