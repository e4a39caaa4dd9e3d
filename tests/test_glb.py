"""The unlit GLB writer of the dashboard's cheap layers: cell rectangles, tone unmapping, and
the binary itself read back field by field."""

import numpy as np
import pytest

from cobev_app.render.glb import (
    LINES,
    TRIANGLES,
    accessor,
    aces_filmic,
    cell_rects,
    glb_bytes,
    quads_glb,
    raster_glb,
    read_glb,
    segments_glb,
    srgb_to_linear,
    tone_unmap,
)


def _rgba(*rows):
    """An image from rows of single letters: '.' transparent, 'a'/'b' two colours."""
    lut = {".": (0, 0, 0, 0), "a": (90, 90, 110, 45), "b": (220, 170, 0, 22)}
    return np.array([[lut[c] for c in row] for row in rows], dtype=np.uint8)


def test_cell_rects_by_hand():
    img = _rgba(
        "aa.b",
        "aa.b",
        "a..b",
    )
    rects, rgba = cell_rects(img)
    # Row 0: runs a[0:2], b[3:4]; row 1 continues both; row 2: a[0:1] is a new run (other
    # columns), b[3:4] continues. Row-major order of the top-left corners.
    assert rects.tolist() == [[0, 0, 2, 2], [3, 0, 4, 3], [0, 2, 1, 3]]
    assert rgba.tolist() == [[90, 90, 110, 45], [220, 170, 0, 22], [90, 90, 110, 45]]


def test_cell_rects_cover_every_visible_pixel_once():
    rng = np.random.default_rng(0)
    for _ in range(100):
        h, w = rng.integers(1, 14, 2)
        img = (rng.integers(0, 3, (h, w, 1)) * np.array([[[40, 80, 120, 60]]])).astype(np.uint8)
        rects, rgba = cell_rects(img)
        cover = np.zeros((h, w), int)
        paint = np.zeros_like(img)
        for (c0, r0, c1, r1), col in zip(rects, rgba, strict=True):
            cover[r0:r1, c0:c1] += 1
            paint[r0:r1, c0:c1] = col
        assert (cover == (img[..., 3] > 0)).all()
        assert (paint == np.where(img[..., 3:] > 0, img, 0)).all()
    assert cell_rects(np.zeros((3, 3, 4), np.uint8))[0].shape == (0, 4)
    with pytest.raises(ValueError, match="RGBA"):
        cell_rects(np.zeros((3, 3, 3), np.uint8))


def test_aces_filmic_matches_three_js_at_known_points():
    # three.js ACESFilmicToneMapping, evaluated by hand: 0 -> 0 (the fit's small negative
    # offset, clamped); an input of 0.6 (exposure 1 / 0.6 = 1 after scaling) of grey:
    # ACESInputMat rows sum to 1, so v = 1: (1 + 0.0245786 - 0.000090537) /
    # (0.983729 + 0.432951 + 0.238081) = 1.0244881 / 1.654761 = 0.619115; ACESOutputMat rows
    # sum to 1 too (the last to 0.99999).
    assert aces_filmic(np.zeros(3)).tolist() == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(aces_filmic(np.full(3, 0.6)), 0.619115, atol=1e-5)
    np.testing.assert_allclose(srgb_to_linear(np.array([0.0, 0.04045, 1.0])),
                               [0.0, 0.04045 / 12.92, 1.0])


def test_tone_unmap_lands_on_the_asked_bytes():
    def encode(lin):  # linear -> sRGB bytes, as the canvas writes them
        lin = np.clip(lin, 0, 1)
        return 255 * np.where(lin <= 0.0031308, lin * 12.92, 1.055 * lin ** (1 / 2.4) - 0.055)

    rng = np.random.default_rng(1)
    rgb = np.concatenate([rng.integers(0, 256, (5000, 3)),
                          [[0, 0, 0], [255, 255, 255], [220, 170, 0], [90, 90, 110]]])
    back = encode(aces_filmic(tone_unmap(rgb).astype(np.float64)))
    assert np.abs(back - rgb).max() < 0.01
    # A saturated yellow needs a blue below zero before the input matrix.
    assert tone_unmap([[220, 170, 0]])[0, 2] < 0


def test_glb_reads_back_field_by_field():
    pos = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], np.float32)
    col = np.array([[1, 0, 0, 1], [0, 1, 0, 1], [0, 0, 1, 0.5]], np.float32)
    data = glb_bytes(pos, col, [0, 1, 2], TRIANGLES, blend=True)
    assert data[:4] == b"glTF" and len(data) % 4 == 0
    doc, binary = read_glb(data)
    material = doc["materials"][0]
    assert material["alphaMode"] == "BLEND" and material["doubleSided"] is False
    assert "KHR_materials_unlit" in material["extensions"]
    prim = doc["meshes"][0]["primitives"][0]
    assert prim["mode"] == TRIANGLES
    np.testing.assert_array_equal(accessor(doc, binary, prim["attributes"]["POSITION"]), pos)
    np.testing.assert_array_equal(accessor(doc, binary, prim["attributes"]["COLOR_0"]), col)
    assert accessor(doc, binary, prim["indices"]).tolist() == [0, 1, 2]
    assert doc["accessors"][0]["max"] == [1.0, 1.0, 0.0]
    with pytest.raises(ValueError, match="outside"):
        glb_bytes(pos, col, [0, 3, 1])
    with pytest.raises(ValueError, match="not a GLB"):
        read_glb(b"glTF" + data[4:-4])


def test_raster_quads_sit_where_the_cells_are():
    # A 2 x 4 raster 8 m wide, 4 m high (2 m cells): one cell at row 0, column 3 (the top
    # right: +x, +y), and a run at row 1, columns 0-1 (bottom left).
    img = _rgba("...a", "bb..")
    doc, binary = read_glb(raster_glb(img, 8.0, 4.0))
    prim = doc["meshes"][0]["primitives"][0]
    pos = accessor(doc, binary, prim["attributes"]["POSITION"]).reshape(-1, 4, 3)
    assert doc["materials"][0]["alphaMode"] == "BLEND"
    # Corners: bottom-left, bottom-right, top-right, top-left (counter-clockwise from +z).
    np.testing.assert_allclose(pos[0, :, :2], [[2, 0], [4, 0], [4, 2], [2, 2]])
    np.testing.assert_allclose(pos[1, :, :2], [[-4, -2], [0, -2], [0, 0], [-4, 0]])
    cross = np.cross(pos[:, 1] - pos[:, 0], pos[:, 2] - pos[:, 0])
    assert (cross[:, 2] > 0).all()  # front faces up
    col = accessor(doc, binary, prim["attributes"]["COLOR_0"]).reshape(-1, 4, 4)
    np.testing.assert_allclose(col[1, :, 3], 22 / 255, rtol=1e-6)
    np.testing.assert_allclose(col[0, 0, :3], tone_unmap([[90, 90, 110]])[0], rtol=1e-6)
    assert raster_glb(np.zeros((2, 2, 4), np.uint8), 1.0, 1.0) is None


def test_segments_and_quads():
    segs = np.array([[[0, 0, 1], [3, 4, 1]], [[1, 1, 1], [2, 2, 1]]], float)
    doc, binary = read_glb(segments_glb(segs, [[255, 0, 0], [0, 0, 255]]))
    prim = doc["meshes"][0]["primitives"][0]
    assert prim["mode"] == LINES and "indices" not in prim
    np.testing.assert_array_equal(accessor(doc, binary, 0), segs.reshape(-1, 3))
    assert doc["materials"][0]["alphaMode"] == "OPAQUE"
    assert segments_glb(np.zeros((0, 2, 3)), np.zeros((0, 3))) is None
    quad = np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]], float)
    doc, binary = read_glb(quads_glb(quad, [[10, 20, 30]]))
    prim = doc["meshes"][0]["primitives"][0]
    assert accessor(doc, binary, prim["indices"]).tolist() == [0, 1, 2, 0, 2, 3]


def test_ribbons_by_hand():
    from cobev_app.render.glb import ribbon_quads

    # A 4 m segment along +x, 1 m wide: extended by 0.5 m at both ends, 0.5 m either side.
    q = ribbon_quads(np.array([[[0, 0, 2], [4, 0, 2]]], float), 1.0)
    np.testing.assert_allclose(q[0], [[-0.5, -0.5, 2], [4.5, -0.5, 2], [4.5, 0.5, 2],
                                      [-0.5, 0.5, 2]])
    # Along +y: the left side is -x; counter-clockwise from +z either way.
    q = ribbon_quads(np.array([[[0, 0, 0], [0, 2, 0]], [[1, 1, 0], [1, 1, 0]]], float),
                     [0.2, 0.4])
    np.testing.assert_allclose(q[0, :, :2], [[0.1, -0.1], [0.1, 2.1], [-0.1, 2.1], [-0.1, -0.1]])
    np.testing.assert_allclose(q[1, :, :2], [[0.8, 0.8], [1.2, 0.8], [1.2, 1.2], [0.8, 1.2]])
    cross = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    assert (cross[:, 2] > 0).all()


def test_keepers_cover_every_variant_and_no_pixel():
    """One keeper per (primitive, alpha mode) the writers produce; each covers no pixel (a
    zero-area triangle whose bounds still span any view, a zero-length line)."""
    from cobev_app.render.glb import KEEPER_EXTENT_M, TRIANGLES, keeper_glbs

    seen = set()
    for data in keeper_glbs().values():
        doc, binary = read_glb(data)
        prim = doc["meshes"][0]["primitives"][0]
        pos = accessor(doc, binary, prim["attributes"]["POSITION"]).astype(float)
        seen.add((prim["mode"], doc["materials"][0]["alphaMode"]))
        if prim["mode"] == TRIANGLES:
            assert np.cross(pos[1] - pos[0], pos[2] - pos[0]) == pytest.approx(np.zeros(3))
            assert np.ptp(pos[:, 0]) == pytest.approx(2 * KEEPER_EXTENT_M)
        else:
            assert (pos[0] == pos[1]).all()
    assert seen == {(m, a) for m in (TRIANGLES, LINES) for a in ("OPAQUE", "BLEND")}
