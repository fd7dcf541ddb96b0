"""Offscreen rendering through EGL/llvmpipe: coverage, outputs that agree, exact projection."""

from __future__ import annotations

import itertools
import os

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from vhand_live.errors import ConfigError
from vhand_live.model import HandPose, kinematics_for
from vhand_live.render import Camera, CameraRig, RenderStyle, Sleeve
from vhand_live.render.placement import place_pair
from vhand_live.render.renderer import (
    COLORS,
    DRAWINGS,
    LIGHTINGS,
    Renderer,
    default_layout,
    keypoint_visibility,
    piece_ranges,
)

OPEN = {"index_mcp_abd": 10, "ring_mcp_abd": 8, "pinky_mcp_abd": 15, "thumb_cmc_abd": 10}
FIST = {
    **{
        f"{f}_{j}": a
        for f in ("index", "middle", "ring", "pinky")
        for j, a in (("mcp_flex", 85.0), ("pip_flex", 100.0), ("dip_flex", 65.0))
    },
    "thumb_cmc_flex": 10,
    "thumb_cmc_abd": 40,
    "thumb_mcp_flex": 45,
    "thumb_ip_flex": 20,
}


@pytest.fixture(scope="module")
def renderer():
    r = Renderer.offscreen(size=(320, 240))
    yield r
    r.close()


@pytest.fixture(scope="module")
def rig():
    return CameraRig.default(size=(320, 240))


def dilated(mask: np.ndarray) -> np.ndarray:
    """The mask grown by one pixel (a point on the silhouette may round to either side)."""
    m = mask > 0
    out = m.copy()
    out[1:] |= m[:-1]
    out[:-1] |= m[1:]
    out[:, 1:] |= m[:, :-1]
    out[:, :-1] |= m[:, 1:]
    return out


def posed_vertices(renderer: Renderer, pose: HandPose) -> tuple[np.ndarray, np.ndarray]:
    mesh = renderer.mesh(pose.hand)
    return mesh.skin_with_normals(kinematics_for(renderer.hand_size).frames(pose))


def test_outputs_agree_with_each_other(renderer, rig):
    style = RenderStyle(background_rgb=(0.2, 0.3, 0.4))
    out = renderer.render(
        HandPose.from_angles(OPEN), rig, outputs=("rgb", "depth", "mask"), style=style
    )
    assert sorted(out) == list(range(9))
    bg = np.rint(np.array(style.background_rgb) * 255).astype(np.uint8)
    for cid, o in out.items():
        assert o.camera_id == cid
        assert o.rgb.shape == (240, 320, 3) and o.rgb.dtype == np.uint8
        assert o.depth_m.shape == (240, 320) and o.depth_m.dtype == np.float32
        assert o.mask.shape == (240, 320) and o.mask.dtype == np.uint8
        hand = o.mask > 0
        assert 0.03 < hand.mean() < 0.5
        np.testing.assert_array_equal(hand, o.depth_m > 0)  # background depth is 0
        np.testing.assert_array_equal(hand, np.any(o.rgb != bg, axis=2))
        assert np.all(o.rgb[~hand] == bg)
        dist = np.linalg.norm(rig[cid].position_m - rig[cid].look_at_m)
        assert np.all(np.abs(o.depth_m[hand] - dist) < 0.2)
        assert set(np.unique(o.mask)) <= set(range(18))


def test_the_hand_covers_the_pixels_its_vertices_project_to(renderer, rig):
    pose = HandPose.from_angles(FIST)
    verts, normals = posed_vertices(renderer, pose)
    for cid in (0, 3, 8):
        cam = rig[cid]
        o = renderer.render(pose, rig, cameras=[cid], outputs=("depth", "mask"))[cid]
        px, z = cam.project(verts)
        w, h = cam.size
        inside = (px[:, 0] > 0) & (px[:, 0] < w - 1) & (px[:, 1] > 0) & (px[:, 1] < h - 1)
        assert inside.mean() > 0.8  # the forearm leaves the image at the bottom
        col, row = np.rint(px[:, 0]).astype(int), np.rint(px[:, 1]).astype(int)
        # every vertex is on the hand, but for a rare one inside a fold of the curled skin
        assert np.mean(dilated(o.mask)[row[inside], col[inside]]) > 0.999
        assert np.mean(o.mask[row[inside], col[inside]] > 0) > 0.95  # the rest: silhouette
        # the silhouette's extent is the vertices' extent (top, left, right stay in the image)
        rows, cols = np.nonzero(o.mask)
        assert abs(rows.min() - px[:, 1].min()) < 1.5
        assert abs(cols.min() - px[inside, 0].min()) < 1.5
        assert abs(cols.max() - px[inside, 0].max()) < 1.5
        # front-facing vertices: the rendered depth is theirs
        view = cam.position_m - verts
        facing = np.einsum("ij,ij->i", normals, view / np.linalg.norm(view, axis=1)[:, None]) > 0.5
        facing &= inside
        depth_at = o.depth_m[row[facing], col[facing]]
        # nothing is drawn behind a vertex that faces the camera (GPU and CPU skin agree; a
        # few vertices in folds of skin, e.g. the thenar pad of a fist, face away locally) ...
        assert np.mean(depth_at <= z[facing] + 0.003) > 0.99
        # ... and most of them are what is seen (the rest are hidden by other fingers)
        assert np.mean(np.abs(depth_at - z[facing]) < 0.003) > 0.6


def test_points_land_exactly_where_k_projects_them(renderer, rig):
    """Each vertex drawn as a 1-px point lights the pixel K rounds it to: GL == OpenCV."""
    pose = HandPose.from_angles(OPEN)
    verts, _ = posed_vertices(renderer, pose)
    style = RenderStyle(drawing="points", point_size_px=1.0)
    for cid in (0, 2, 7):
        cam = rig[cid]
        o = renderer.render(pose, rig, cameras=[cid], style=style, outputs=("mask",))[cid]
        px, _ = cam.project(verts)
        expected = set(
            zip(np.rint(px[:, 1]).astype(int), np.rint(px[:, 0]).astype(int), strict=True)
        )
        lit = set(zip(*np.nonzero(o.mask), strict=True))
        # a half-pixel error would move most points to a neighbouring pixel
        assert len(lit & expected) / len(lit) > 0.995


def test_keypoints_land_on_the_mask_and_on_their_part(renderer, rig):
    pose = HandPose.from_angles(OPEN)
    kp = kinematics_for(renderer.hand_size).keypoints(pose)[0]
    out = renderer.render(pose, rig, cameras=[0], outputs=("depth", "mask"))[0]
    px, visible = keypoint_visibility(rig[0], kp, out.depth_m)
    assert visible.all()  # an open palm facing the camera hides none of its joints
    col, row = np.rint(px[:, 0]).astype(int), np.rint(px[:, 1]).astype(int)
    assert np.all(dilated(out.mask)[row, col])  # tips lie on the silhouette itself
    labels = out.mask[row, col]
    assert np.mean(labels > 0) > 0.8
    # just inside the tips: the distal parts; the middle finger's PIP: its proximal/middle part
    near_tip = 0.8 * kp[[4, 8, 12, 16, 20]] + 0.2 * kp[[3, 7, 11, 15, 19]]
    tip_px = np.rint(rig[0].project(near_tip)[0]).astype(int)
    assert list(out.mask[tip_px[:, 1], tip_px[:, 0]]) == [4, 7, 10, 13, 16]
    assert labels[10] in (8, 9)
    # through the OpenGL matrices the same keypoints land within 0.5 px
    cam = rig[0]
    clip = (cam.projection_gl @ cam.modelview_gl @ np.c_[kp, np.ones(21)].T).T
    ndc = clip[:, :2] / clip[:, 3:]
    w, h = cam.size
    gl_px = np.stack([(ndc[:, 0] + 1) * w / 2 - 0.5, (1 - ndc[:, 1]) * h / 2 - 0.5], axis=1)
    assert np.abs(gl_px - px).max() < 0.5


def test_a_fist_hides_its_fingertips_from_behind(renderer, rig):
    pose = HandPose.from_angles(FIST)
    kp = kinematics_for(renderer.hand_size).keypoints(pose)[0]
    back = 7  # back-bottom-left: sees the back of the hand
    out = renderer.render(pose, rig, cameras=[back], outputs=("depth",))[back]
    _, visible = keypoint_visibility(rig[back], kp, out.depth_m)
    assert not visible[[8, 12, 16]].any()
    assert visible[[5, 9, 13]].all()  # the knuckles are in view


@pytest.mark.parametrize("drawing", DRAWINGS)
@pytest.mark.parametrize("lighting", LIGHTINGS)
@pytest.mark.parametrize("colors", COLORS)
def test_every_style_renders(renderer, rig, drawing, lighting, colors):
    style = RenderStyle(drawing=drawing, lighting=lighting, colors=colors)
    o = renderer.render(
        HandPose.from_angles(OPEN), rig, cameras=[0], style=style, outputs=("rgb", "mask")
    )[0]
    covered = (o.mask > 0).mean()
    solid = {"solid": (0.05, 0.4), "lines": (0.02, 0.4), "points": (0.005, 0.3)}[drawing]
    assert solid[0] < covered < solid[1]
    lit = o.rgb[o.mask > 0].astype(float)
    assert lit.std(axis=0).max() > 3  # shaded, not flat


def test_styles_differ_as_described(renderer, rig):
    pose = HandPose.from_angles(OPEN)

    big = CameraRig.default(size=(640, 480))  # points are sparse only at a finer resolution

    def image(**kw):
        return renderer.render(
            pose, big, cameras=[0], style=RenderStyle(**kw), outputs=("rgb", "mask")
        )[0]

    solid, lines, points = image(), image(drawing="lines"), image(drawing="points")
    assert (points.mask > 0).sum() < (lines.mask > 0).sum() < (solid.mask > 0).sum()
    phong, diffuse = image(lighting="phong"), image(lighting="diffuse")
    assert np.abs(phong.rgb.astype(int) - diffuse.rgb.astype(int)).max() > 10
    fingers = image(colors="fingers")
    mean = {lab: fingers.rgb[fingers.mask == lab].mean(axis=0) for lab in (7, 10, 13, 16)}
    assert mean[10][1] > mean[10][0] and mean[10][1] > mean[10][2]  # middle finger green
    assert mean[13][2] > mean[13][0]  # ring finger blue
    skin = solid.rgb[solid.mask == 1].mean(axis=0)
    assert skin[0] > skin[1] > skin[2]  # skin: red > green > blue


def test_left_hand_is_the_mirror_image_on_screen(renderer):
    cam = Camera((0.0, 0.07, 0.4), (0.0, 0.07, 0.0), size=(320, 240), fov_y_deg=55)
    right = renderer.render(HandPose.from_angles(OPEN), [cam], outputs=("mask",))[0].mask > 0
    left = renderer.render(HandPose.from_angles(OPEN, hand="left"), [cam], outputs=("mask",))
    mirrored = left[0].mask[:, ::-1] > 0
    # principal point at (w - 1) / 2: the image mirror is exact up to rasterisation
    iou = (right & mirrored).sum() / (right | mirrored).sum()
    assert iou > 0.97


def test_draw_into_a_viewport_matches_render(renderer, rig):
    pose = HandPose.from_angles(FIST)
    cam = rig[3]
    fbo = renderer.ctx.simple_framebuffer((640, 240))
    fbo.use()
    fbo.clear(1.0, 0.0, 0.0, 1.0)
    renderer.draw(pose, cam, (320, 0, 320, 240), framebuffer=fbo)  # right half, top-left origin
    shot = np.frombuffer(fbo.read(components=3), dtype=np.uint8).reshape(240, 640, 3)[::-1]
    assert np.all(shot[:, :320] == (255, 0, 0))  # left half untouched
    expected = renderer.render(pose, rig, cameras=[3])[3].rgb
    assert np.mean(np.abs(shot[:, 320:].astype(int) - expected.astype(int)) > 8) < 0.002
    # offscreen the alpha carries the part label; a window's alpha stays opaque
    alpha = np.frombuffer(fbo.read(components=4), dtype=np.uint8).reshape(240, 640, 4)[..., 3]
    assert np.all(alpha == 255)
    fbo.release()


def test_every_output_set_gives_the_same_pixels(renderer, rig):
    """RGB, depth and mask do not depend on which other outputs are read with them."""
    pose = HandPose.from_angles(FIST)
    full = renderer.render(pose, rig, cameras=[1, 6], outputs=("rgb", "depth", "mask"))
    for outputs in (("rgb",), ("depth",), ("mask",), ("rgb", "depth"), ("rgb", "mask")):
        part = renderer.render(pose, rig, cameras=[1, 6], outputs=outputs)
        for cid in (1, 6):
            for name, attr in (("rgb", "rgb"), ("depth", "depth_m"), ("mask", "mask")):
                got = getattr(part[cid], attr)
                if name in outputs:
                    np.testing.assert_array_equal(got, getattr(full[cid], attr))
                else:
                    assert got is None


def test_depth_at_reads_what_the_depth_output_holds(renderer, rig):
    pose = HandPose.from_angles(FIST)
    full = renderer.render(pose, rig, cameras=[2, 5], outputs=("depth",))
    renderer.render(pose, rig, cameras=[2, 5], outputs=("rgb",))
    rng = np.random.default_rng(3)
    for cid in (2, 5):
        cols, rows = rng.integers(0, 320, 3000), rng.integers(0, 240, 3000)
        got = renderer.depth_at(cid, cols, rows)
        want = full[cid].depth_m[rows, cols]
        np.testing.assert_array_equal(got > 0, want > 0)  # background is 0 in both
        assert 0 < (want > 0).mean() < 0.6
        np.testing.assert_allclose(got, want, atol=2e-5)
    with pytest.raises(ConfigError, match="camera 7"):
        renderer.depth_at(7, [0], [0])
    with pytest.raises(ConfigError, match="inside 320x240"):
        renderer.depth_at(2, [320], [0])


def test_a_new_pose_is_drawn_after_the_same_one_twice(renderer, rig):
    """The renderer skins a pose once for several views; a changed pose is skinned again."""
    open_hand, fist = HandPose.from_angles(OPEN), HandPose.from_angles(FIST)
    first = renderer.render(open_hand, rig, cameras=[0], outputs=("mask",))[0].mask.copy()
    again = renderer.render(open_hand, rig, cameras=[0], outputs=("mask",))[0].mask
    np.testing.assert_array_equal(first, again)
    both = HandPose.concatenate([open_hand, fist])
    closed = renderer.render(both, rig, cameras=[0], outputs=("mask",), index=1)[0].mask
    assert (closed > 0).sum() < 0.8 * (first > 0).sum()
    shift_m = np.array([0.02, 0.0, 0.0])
    moved = open_hand.replace(root_position_m=open_hand.root_position_m + shift_m)
    shifted = renderer.render(moved, rig, cameras=[0], outputs=("mask",))[0].mask
    assert not np.array_equal(shifted, first)


def _snapshot(out):
    return {c: (o.rgb.copy(), o.depth_m.copy(), o.mask.copy()) for c, o in out.items()}


def _address(out):
    return out[0].rgb.__array_interface__["data"][0]


def test_outputs_held_are_kept_and_recycled_images_are_reset(renderer, rig):
    """A render never writes into images whose outputs are still held; once dropped, their
    memory is filled again, and what an earlier render or a caller left in it (hands elsewhere,
    background images, another background colour, pixels written over) is gone."""
    outputs = ("rgb", "depth", "mask")
    open_hand, fist = HandPose.from_angles(OPEN), HandPose.from_angles(FIST)
    grey, blue = RenderStyle(), RenderStyle(background_rgb=(0.1, 0.2, 0.7))
    rng = np.random.default_rng(5)
    images = {c: rng.integers(0, 256, (240, 320, 3), dtype=np.uint8) for c in (1, 4)}
    # images of other sizes, dropped, fill the renderer's store first
    for cameras in ([0], [0, 1], [0, 1, 2], [0], [0, 1], [0, 1, 2]):
        renderer.render(fist, rig, cameras=cameras, outputs=outputs)
    kept = renderer.render(open_hand, rig, style=grey, outputs=outputs)
    want = _snapshot(kept)
    # other hands, images and colours while the first outputs are held
    for style, extra in ((blue, {"backgrounds": images}), (grey, {}), (blue, {})):
        renderer.render(fist, rig, style=style, outputs=outputs, **extra)
    for cid, arrays in want.items():
        for a, b in zip(arrays, (kept[cid].rgb, kept[cid].depth_m, kept[cid].mask), strict=True):
            np.testing.assert_array_equal(a, b)
    # dropped (after a caller wrote into them), their images are used again: the same pixels
    # as a render into fresh memory
    address = _address(kept)
    kept[0].rgb[:] = 7
    kept[4].depth_m[:] = 5.0
    kept[8].mask[:] = 3
    del kept
    renderer.render(fist, rig, style=blue, outputs=outputs, backgrounds=images)
    again = renderer.render(open_hand, rig, style=grey, outputs=outputs)
    reused = _address(again) == address
    for cid, arrays in want.items():
        for a, b in zip(arrays, (again[cid].rgb, again[cid].depth_m, again[cid].mask), strict=True):
            np.testing.assert_array_equal(a, b)
    assert reused or any(
        _address(renderer.render(open_hand, rig, style=grey, outputs=outputs)) == address
        for _ in range(3)
    ), "the dropped images were never used again"


def test_switching_between_presets_keeps_each_style(renderer, rig):
    """The fast and quality styles are two shader programs, each holding its own settings."""
    pose = HandPose.from_angles(OPEN)
    fast = RenderStyle.preset("fast")
    first = renderer.render(pose, rig, cameras=[0, 5], style=fast)
    want = {c: o.rgb.copy() for c, o in first.items()}
    darker = renderer.render(pose, rig, cameras=[0], style=RenderStyle(skin_rgb=(0.4, 0.3, 0.2)))
    assert not np.array_equal(darker[0].rgb, want[0])
    quality = renderer.render(pose, rig, cameras=[0], style=RenderStyle.preset("quality"))
    assert not np.array_equal(quality[0].rgb, want[0])
    back = renderer.render(pose, rig, cameras=[0, 5], style=fast)
    for cid in (0, 5):
        np.testing.assert_array_equal(back[cid].rgb, want[cid])


def test_default_layout_has_five_areas():
    layout = default_layout((1280, 720))
    assert len(layout) == 5 and layout[0].camera_id == 0
    assert layout[0].rect == (0, 0, 640, 720)
    area = sum(w * h for _, _, w, h in (v.rect for v in layout))
    assert area == 1280 * 720
    with pytest.raises(ConfigError, match="1 to 5"):
        default_layout((1280, 720), camera_ids=range(6))


def test_bad_requests_are_rejected(renderer, rig):
    pose = HandPose.rest()
    with pytest.raises(ConfigError, match="outputs"):
        renderer.render(pose, rig, outputs=("normals",))
    with pytest.raises(ConfigError, match="no camera with id 42"):
        renderer.render(pose, rig, cameras=[42])
    with pytest.raises(ConfigError, match="drawing"):
        RenderStyle(drawing="dots")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="background_rgb"):
        RenderStyle(background_rgb=(2.0, 0.0, 0.0))
    with pytest.raises(ConfigError, match="HandPose"):
        renderer.render({"angles": []}, rig)  # type: ignore[arg-type]


def test_cameras_of_different_sizes_render_in_one_call(renderer):
    rig = CameraRig.default(size=(320, 240))
    small = rig[4].resized((160, 120))
    wide = rig[0].resized((400, 200))
    out = renderer.render(HandPose.from_angles(FIST), [wide, small], outputs=("rgb", "mask"))
    assert out[0].rgb.shape == (200, 400, 3) and out[4].mask.shape == (120, 160)
    alone = renderer.render(HandPose.from_angles(FIST), [small], outputs=("mask",))[4].mask
    np.testing.assert_array_equal(out[4].mask, alone)
    assert (out[0].mask > 0).mean() > 0.03


def test_the_row_stride_is_checked_and_the_copy_path_gives_the_same_images(renderer, rig):
    """Rectangles are read straight into place only where GL_PACK_ROW_LENGTH reads back as set
    (here: libglvnd dispatches to the EGL context); without it they are read whole and copied
    into place, with the same bytes."""
    assert renderer._sync.can_set_row_length
    pose = HandPose.from_angles(FIST)
    outputs = ("rgb", "depth", "mask")
    strided = _snapshot(renderer.render(pose, rig, outputs=outputs))
    pixel_store = renderer._sync._pixel_store
    renderer._sync._pixel_store = None
    try:
        copied = _snapshot(renderer.render(pose, rig, outputs=outputs))
    finally:
        renderer._sync._pixel_store = pixel_store
    assert strided.keys() == copied.keys()
    for cid, arrays in strided.items():
        for a, b in zip(arrays, copied[cid], strict=True):
            np.testing.assert_array_equal(a, b)


@given(
    count=st.integers(0, 100_000),
    pieces=st.integers(1, 1024),
    multiple=st.sampled_from([1, 3]),
)
def test_piece_ranges_cover_every_item_once_in_whole_primitives(count, pieces, multiple):
    parts = piece_ranges(count, pieces, multiple)
    assert 1 <= len(parts) <= max(pieces, 1)
    assert parts[0][0] == 0
    for (first, n), (after, _) in itertools.pairwise(parts):
        assert after == first + n  # consecutive, no gap and no overlap
    assert parts[-1][0] + parts[-1][1] == count
    for _, n in parts[:-1]:
        assert n > 0 and n % multiple == 0
    if len(parts) > 1:  # about the same size: no part larger than the even share rounded up
        assert max(n for _, n in parts) <= -(-count // (pieces * multiple)) * multiple


@pytest.mark.parametrize(
    "style",
    [
        RenderStyle(),
        RenderStyle.preset("quality"),
        RenderStyle(drawing="lines"),
        RenderStyle(drawing="points", point_size_px=3.0),
    ],
    ids=["default", "quality", "lines", "points"],
)
def test_a_frame_in_pieces_is_the_frame_drawn_in_one_go(renderer, rig, style, monkeypatch):
    """set_frame_pieces cuts the skinning pass and every draw into parts with a scheduling
    point (sched_yield) between them: the same pixels, depth and masks, two hands too; one
    piece (the default) yields nowhere."""
    yields = []
    monkeypatch.setattr(os, "sched_yield", lambda: yields.append(1))
    pair = place_pair(
        {"right": HandPose.from_angles(FIST), "left": HandPose.from_angles(OPEN, hand="left")}
    )
    other = place_pair(
        {"right": HandPose.from_angles(OPEN), "left": HandPose.from_angles(FIST, hand="left")}
    )
    outputs = ("rgb", "depth", "mask")
    sleeve = Sleeve()  # skinned and drawn in pieces too
    try:
        want = _snapshot(
            renderer.render(pair, rig, cameras=[0, 3], style=style, outputs=outputs, sleeve=sleeve)
        )
        assert not yields and renderer.frame_pieces == 1
        renderer.render(other, rig, cameras=[0], style=style)  # the next render skins again
        renderer.set_frame_pieces(7)
        assert renderer.frame_pieces == 7
        got = renderer.render(
            pair, rig, cameras=[0, 3], style=style, outputs=outputs, sleeve=sleeve
        )
    finally:
        renderer.set_frame_pieces(1)
    # two hands: 7 skinning parts each, 7 draw parts per hand per view, and the stages
    assert len(yields) >= 2 * 7 + 2 * 2 * 7
    for cid, arrays in want.items():
        for a, b in zip(arrays, (got[cid].rgb, got[cid].depth_m, got[cid].mask), strict=True):
            np.testing.assert_array_equal(a, b)
    with pytest.raises(ConfigError, match="pieces must be >= 1"):
        renderer.set_frame_pieces(0)
