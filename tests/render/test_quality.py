"""The renderer's realism features, really drawn through EGL/llvmpipe: multisampling with an
exact label/depth resolve, background images, sleeves, coloured lights, ambient occlusion and
skin detail; the fast and quality presets."""

from __future__ import annotations

import numpy as np
import pytest

from vhand_live.dataset.variety import light_rgb
from vhand_live.errors import ConfigError
from vhand_live.model import HandPose
from vhand_live.render import CameraRig, Light, Renderer, RenderStyle, Sleeve, build_hand_mesh
from vhand_live.render.mesh import PART_DIGIT

SIZE = (160, 120)
FIST = HandPose.from_angles(
    {
        **{
            f"{f}_{j}": a
            for f in ("index", "middle", "ring", "pinky")
            for j, a in (("mcp_flex", 85.0), ("pip_flex", 100.0), ("dip_flex", 65.0))
        },
        "thumb_cmc_abd": 40.0,
        "thumb_mcp_flex": 30.0,
        "thumb_ip_flex": 30.0,
    }
)
OPEN = HandPose.from_angles({"index_mcp_abd": 8.0, "ring_mcp_abd": 8.0, "pinky_mcp_abd": 14.0})


@pytest.fixture(scope="module")
def renderer():
    with Renderer.offscreen(size=SIZE) as r:
        yield r


@pytest.fixture(scope="module")
def rig():
    return CameraRig.default(size=SIZE)


def luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb.astype(np.float64) @ (0.2126, 0.7152, 0.0722)


def test_style_validation_is_one_line() -> None:
    for make, text in (
        (lambda: Light((0.0, 0.0, 0.0)), "must not be zero"),
        (lambda: Light((0, 0, 1), rgb=(1, -1, 1)), "light rgb"),
        (lambda: RenderStyle(samples=3), "samples must be one of"),
        (lambda: RenderStyle(lights=()), "lights must be 1 to 4"),
        (lambda: RenderStyle.preset("ultra"), "preset must be one of"),
        (lambda: Sleeve(radius_scale=0.5), "radius_scale"),
    ):
        with pytest.raises(ConfigError) as info:
            make()
        assert text in str(info.value) and "\n" not in str(info.value)
    quality = RenderStyle.preset("quality", skin_rgb=(0.5, 0.4, 0.3))
    assert quality.samples == 4 and quality.occlusion and quality.skin_detail
    assert quality.skin_rgb == (0.5, 0.4, 0.3)
    assert RenderStyle.preset("fast") == RenderStyle()


def test_multisampling_smooths_colour_and_keeps_labels_and_depth_exact(renderer, rig) -> None:
    outputs = ("rgb", "depth", "mask")
    dark = (0.0, 0.0, 0.0)
    fast = renderer.render(
        FIST, rig, cameras=[0, 5], style=RenderStyle(background_rgb=dark), outputs=outputs
    )
    msaa = renderer.render(
        FIST,
        rig,
        cameras=[0, 5],
        style=RenderStyle(samples=4, background_rgb=dark),
        outputs=outputs,
    )
    for cam in (0, 5):
        f, q = fast[cam], msaa[cam]
        # every pixel the mask calls hand has the depth of a hand sample, and only those
        assert np.array_equal(q.mask > 0, q.depth_m > 0)
        assert set(np.unique(q.mask)) <= set(range(18))
        # the majority rule matches the single-sample coverage almost everywhere
        assert np.mean((q.mask > 0) == (f.mask > 0)) > 0.99
        both = (q.mask > 0) & (f.mask > 0) & (q.mask == f.mask)
        # the nearest of four samples inside the pixel: within a millimetre of its centre's
        assert np.median(np.abs(q.depth_m[both] - f.depth_m[both])) < 1e-3
        # anti-aliased silhouette: pixels between hand and background appear
        lf, lq = luminance(f.rgb), luminance(q.rgb)
        hand_level = np.median(lq[q.mask > 0])
        lo, hi = 0.1 * hand_level, 0.6 * hand_level
        partial_q = np.sum((lq > lo) & (lq < hi))
        partial_f = np.sum((lf > lo) & (lf < hi))
        assert partial_q > 1.5 * max(partial_f, 1)


def test_depth_at_agrees_with_the_resolved_depth(renderer, rig) -> None:
    out = renderer.render(
        FIST, rig, cameras=[0], style=RenderStyle(samples=4), outputs=("rgb", "depth")
    )
    depth = out[0].depth_m
    rows, cols = np.nonzero(depth > 0)
    pick = np.linspace(0, len(rows) - 1, 50).astype(int)
    sampled = renderer.depth_at(0, cols[pick], rows[pick])
    assert np.allclose(sampled, depth[rows[pick], cols[pick]], atol=5e-4)


def test_background_images_sit_behind_the_hand(renderer, rig) -> None:
    rng = np.random.default_rng(5)
    w, h = SIZE
    images = {c: rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for c in (0, 3)}
    out = renderer.render(
        OPEN, rig, cameras=[0, 3], outputs=("rgb", "depth", "mask"), backgrounds=images
    )
    for cam, image in images.items():
        o = out[cam]
        bg = o.mask == 0
        assert bg.mean() > 0.5
        assert np.array_equal(o.rgb[bg], image[bg])
        assert np.all(o.depth_m[bg] == 0)
        assert np.mean(np.all(o.rgb[~bg] == image[~bg], axis=1)) < 0.01
    with pytest.raises(ConfigError, match="background of camera 0"):
        renderer.render(OPEN, rig, cameras=[0], backgrounds={0: images[0][:10]})


def test_a_sleeve_hides_the_forearm_and_is_not_the_hand(renderer, rig) -> None:
    plain = renderer.render(OPEN, rig, cameras=[0], outputs=("rgb", "depth", "mask"))[0]
    sleeve = Sleeve(srgb=(0.1, 0.2, 0.9), wrist_gap_m=0.005, radius_scale=1.2)
    covered = renderer.render(
        OPEN, rig, cameras=[0], outputs=("rgb", "depth", "mask"), sleeve=sleeve
    )[0]
    forearm = 17
    assert np.sum(covered.mask == forearm) < 0.2 * np.sum(plain.mask == forearm)
    cloth = (covered.depth_m > 0) & (covered.mask == 0)
    assert cloth.sum() > 0.5 * np.sum(plain.mask == forearm)
    blue = covered.rgb[cloth].astype(float)
    assert np.median(blue[:, 2] - blue[:, 0]) > 30  # shaded, but the sleeve's blue
    # the hand itself is drawn as before
    hand = plain.mask.copy()
    hand[hand == forearm] = 0
    assert np.mean(covered.mask[hand > 0] == hand[hand > 0]) > 0.97


def test_colour_temperature_tints_the_skin(renderer, rig) -> None:
    def mean_ratio(kelvin: float) -> float:
        style = RenderStyle(
            lights=(Light((0.0, 0.3, 1.0), light_rgb(kelvin, 1.0)),),
            ambient_rgb=(0.05, 0.05, 0.05),
            skin_rgb=(0.7, 0.7, 0.7),
        )
        o = renderer.render(OPEN, rig, cameras=[0], style=style, outputs=("rgb", "mask"))[0]
        rgb = o.rgb[o.mask > 0].astype(float)
        return float(rgb[:, 0].mean() / rgb[:, 2].mean())

    assert mean_ratio(2700.0) > 1.3 > mean_ratio(6500.0) > 0.8 > mean_ratio(15000.0)


def test_ambient_occlusion_only_darkens(renderer, rig) -> None:
    base = RenderStyle(ambient_rgb=(0.5, 0.5, 0.5))
    without = renderer.render(FIST, rig, cameras=[0, 5], style=base, outputs=("rgb", "mask"))
    occluded = renderer.render(
        FIST,
        rig,
        cameras=[0, 5],
        style=RenderStyle(ambient_rgb=(0.5, 0.5, 0.5), occlusion=True),
        outputs=("rgb", "mask"),
    )
    for cam in (0, 5):
        hand = without[cam].mask > 0
        a, b = luminance(without[cam].rgb)[hand], luminance(occluded[cam].rgb)[hand]
        assert np.all(b <= a + 1.0)
        assert np.mean(b < a - 2.0) > 0.05  # the curled fingers shade each other and the palm


def test_skin_detail_draws_creases_on_the_palm_side(renderer, rig) -> None:
    # camera 0 sees the palm of the rest pose
    plain = renderer.render(OPEN, rig, cameras=[0], outputs=("rgb", "mask"))[0]
    detailed = renderer.render(
        OPEN, rig, cameras=[0], style=RenderStyle(skin_detail=True), outputs=("rgb", "mask")
    )[0]
    hand = plain.mask > 0
    delta = luminance(detailed.rgb)[hand] - luminance(plain.rgb)[hand]
    darker = np.mean(delta < -8.0)
    assert 0.01 < darker < 0.4  # lines, not a darker hand
    assert np.array_equal(plain.mask, detailed.mask)


def test_drawing_only_around_the_hands_gives_the_whole_tiles_images(renderer, rig) -> None:
    """The GPU clears, draws, resolves and reads only where the hands and sleeves can cover a
    pixel, and the rest of each image is filled in memory; every image, and depth_at, is the
    same, to the byte, as when whole tiles are drawn: both presets, with backgrounds and a
    sleeve, for two hands, drawn as points, with the hand cut by the image's edge, and from a
    camera that does not see the hand at all."""
    from vhand_live.render.placement import pair_rig, place_pair

    rng = np.random.default_rng(3)
    images = {c.id: rng.integers(0, 256, (SIZE[1], SIZE[0], 3), dtype=np.uint8) for c in rig}
    pair = place_pair({"right": HandPose.rest(hand="right"), "left": HandPose.rest(hand="left")})
    near = CameraRig.default(size=SIZE)
    near.by_id(0).zoom(2.5)  # the hand runs off the image
    near.by_id(3).rotate("y", 70.0)  # the hand is beside this camera's view
    quality = RenderStyle.preset("quality")
    fast = RenderStyle.preset("fast")
    cases = [
        (FIST, rig, quality, {}),
        (OPEN, rig, quality, {"backgrounds": images, "sleeve": Sleeve()}),
        (OPEN, rig, fast, {"backgrounds": images, "sleeve": Sleeve()}),
        (pair, pair_rig(SIZE), quality, {}),
        (pair, pair_rig(SIZE), fast, {}),
        (OPEN, rig, RenderStyle.preset("quality", drawing="points", point_size_px=9.0), {}),
        (OPEN, rig, RenderStyle(drawing="lines"), {}),
        (FIST, near, quality, {"backgrounds": images}),
        (FIST, near, fast, {}),
    ]
    cols, rows = (a.ravel() for a in np.meshgrid(np.arange(SIZE[0]), np.arange(SIZE[1])))
    saw_an_empty_view = False
    for pose, cams, style, extra in cases:
        got = {}
        for whole in (True, False):
            renderer._draw_whole_tiles = whole
            out = renderer.render(pose, cams, style=style, outputs=OUTPUTS, **extra)
            got[whole] = {
                c: (o.rgb.copy(), o.mask.copy(), o.depth_m.copy(), renderer.depth_at(c, cols, rows))
                for c, o in out.items()
            }
        renderer._draw_whole_tiles = False
        for cam_id, whole_images in got[True].items():
            for name, a, b in zip(
                (*OUTPUTS, "depth_at"), whole_images, got[False][cam_id], strict=True
            ):
                assert np.array_equal(a, b), (cam_id, name)
            saw_an_empty_view |= not np.any(whole_images[1])
        assert any(np.any(m[1] > 0) for m in got[False].values())
    assert saw_an_empty_view


OUTPUTS = ("rgb", "mask", "depth")


def test_skin_detail_has_no_seam_where_the_palm_meets_a_digit(renderer) -> None:
    """The palm's skin (label 1) carries no digit coordinate, so detail drawn at a digit's
    first joint would stop at the triangle edges of the label border: a saw-tooth line on the
    back of the hand and the thenar. Across that border the detail must darken both sides
    alike (a seam drew a step of 2-5 grey levels here)."""
    rig = CameraRig.default(size=(320, 240))
    proximal = (2, 5, 8, 11, 14)  # thumb metacarpal, the fingers' proximal phalanges
    for pose in (FIST, OPEN):
        plain = renderer.render(pose, rig, outputs=("rgb", "mask"))
        detailed = renderer.render(
            pose, rig, style=RenderStyle(skin_detail=True), outputs=("rgb", "mask")
        )
        for cam in rig:
            mask = plain[cam.id].mask
            darkening = luminance(plain[cam.id].rgb) - luminance(detailed[cam.id].rgb)
            palm, digit = mask == 1, np.isin(mask, proximal)
            near_palm = next_to(palm) & digit
            near_digit = next_to(digit) & palm
            assert near_palm.sum() > 10 and near_digit.sum() > 10
            step = darkening[near_palm].mean() - darkening[near_digit].mean()
            assert abs(step) < 1.5, (cam.id, step)


def next_to(region: np.ndarray) -> np.ndarray:
    return (
        np.roll(region, 1, 0)
        | np.roll(region, -1, 0)
        | np.roll(region, 1, 1)
        | np.roll(region, -1, 1)
    )


def test_mesh_chain_coordinate_is_continuous_across_joints() -> None:
    mesh = build_hand_mesh()
    assert mesh.detail is not None and mesh.palmar is not None
    labels = mesh.part_label
    digit = np.asarray(PART_DIGIT)[labels]
    chain = mesh.detail[:, 0]
    on_digit = digit >= 0
    assert chain[on_digit].min() > -0.5 and chain[on_digit].max() < 3.5
    # along each edge between two parts of one digit the coordinate changes little
    edges = np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]])
    a, b = edges[:, 0], edges[:, 1]
    across = (labels[a] != labels[b]) & (digit[a] >= 0) & (digit[a] == digit[b])
    assert across.sum() > 50
    # in metres along the bone, a step no longer than the edge itself (a coordinate that
    # restarted at the joint would jump by a whole bone, 15-50 mm, on ~4 mm edges)
    bone = np.minimum(mesh.detail[a, 1], mesh.detail[b, 1])[across]
    step_m = np.abs(chain[a[across]] - chain[b[across]]) * bone
    edge_m = np.linalg.norm(mesh.vertices_m[a[across]] - mesh.vertices_m[b[across]], axis=1)
    assert np.percentile(step_m / edge_m, 95) < 1.5
    assert mesh.palmar.min() >= 0.0 and mesh.palmar.max() <= 1.0


def test_part_borders_inside_a_finger_are_straight_lines() -> None:
    """The border between two parts of a finger is the joint's plane seen through the
    triangles, not the mesh's edges: its pixels lie on a line (within pixel quantisation).
    With labels flat per triangle the same borders stray 1.3-1.8 px from their line here."""
    cam = CameraRig.default(size=(320, 240)).by_id(0)
    cam.zoom(2.0)
    with Renderer.offscreen(size=(320, 240)) as big:
        mask = big.render(OPEN, [cam], outputs=("mask",))[0].mask
    for proximal in (5, 8, 11, 14, 6, 9):  # PIP borders of four fingers, two DIP borders
        a, b = mask == proximal, mask == proximal + 1
        border = b & (np.roll(a, 1, 0) | np.roll(a, -1, 0) | np.roll(a, 1, 1) | np.roll(a, -1, 1))
        rows, cols = np.nonzero(border)
        assert len(rows) >= 8
        pts = np.stack([cols, rows], axis=1).astype(float)
        pts -= pts.mean(axis=0)
        # RMS distance of the border pixels from their best-fit line (PCA)
        residual = np.linalg.svd(pts, compute_uv=False)[1] / np.sqrt(len(pts))
        assert residual < 0.9, (proximal, residual)
