"""The ceiling renderer: projection geometry, anti-aliasing, lighting, noise and the I420 layout."""

import math

import cv2
import numpy as np
import pytest

from robotctl.errors import ConfigError
from sim_backend.camera import CeilingPatch, CeilingRenderer, Lighting, PinholeCamera

CAM = PinholeCamera()
QUIET = Lighting(noise_std=0.0)
BACKGROUND = (200, 200, 195)


def one_patch(centre=(2.0, 2.0), radius=0.12, rgb=(170, 40, 40), **kw) -> CeilingRenderer:
    return CeilingRenderer(CAM, [CeilingPatch("red", centre, radius, rgb)], **kw)


def luma_centroid(frame: np.ndarray) -> tuple[float, float]:
    """Coverage-weighted centroid of a dark patch on the flat background (noise-free frame)."""
    y = frame[: CAM.height].astype(float)
    bg = np.median(y)
    weight = bg - y
    weight[weight < 0] = 0
    vv, uu = np.mgrid[: CAM.height, : CAM.width]
    return float((weight * uu).sum() / weight.sum()), float((weight * vv).sum() / weight.sum())


def test_camera_intrinsics_follow_the_field_of_view():
    assert CAM.fx == pytest.approx(160 / math.tan(math.radians(53.5 / 2)))
    assert CAM.fy == pytest.approx(120 / math.tan(math.radians(41.4 / 2)))
    assert (CAM.cx, CAM.cy) == (159.5, 119.5)


def test_patch_straight_above_is_at_the_image_centre():
    r = one_patch(lighting=QUIET)
    pose = (2.0, 2.0, 0.7)
    assert r.true_centres(pose)["red"] == pytest.approx((CAM.cx, CAM.cy))
    u, v = luma_centroid(r.render(pose))
    assert (u, v) == pytest.approx((CAM.cx, CAM.cy), abs=0.02)


def test_moving_forward_moves_the_patch_down_the_image():
    r = one_patch(lighting=QUIET)
    heading = 0.4
    (u0, v0) = r.true_centres((2.0, 2.0, heading))["red"]
    step = 0.1
    pose = (2.0 + step * math.cos(heading), 2.0 + step * math.sin(heading), heading)
    u1, v1 = r.true_centres(pose)["red"]
    assert u1 == pytest.approx(u0)
    assert v1 - v0 == pytest.approx(step / CAM.ceiling_height_m * CAM.fy)
    mu, mv = luma_centroid(r.render(pose))
    assert (mu, mv) == pytest.approx((u1, v1), abs=0.02)


def test_a_patch_to_the_right_appears_right_of_centre():
    # heading 0 faces +x, so the robot's right is -y
    r = one_patch(centre=(2.0, 1.8), lighting=QUIET)
    u, v = r.true_centres((2.0, 2.0, 0.0))["red"]
    assert u == pytest.approx(CAM.cx + 0.2 / 2.0 * CAM.fx)
    assert v == pytest.approx(CAM.cy)


@pytest.mark.parametrize("turn", [0.3, -1.1, 2.5])
def test_turning_rotates_the_patch_about_the_image_centre(turn):
    # a patch 0.3 m ahead; turning left by `turn` puts it at angle `turn` to the right
    r = one_patch(centre=(2.3, 2.0), lighting=QUIET)
    u, v = r.true_centres((2.0, 2.0, turn))["red"]
    d = 0.3 / CAM.ceiling_height_m
    assert (u, v) == pytest.approx(
        (CAM.cx + d * math.sin(turn) * CAM.fx, CAM.cy - d * math.cos(turn) * CAM.fy)
    )
    assert luma_centroid(r.render((2.0, 2.0, turn))) == pytest.approx((u, v), abs=0.03)


def test_unproject_inverts_project_on_arrays():
    pose = (1.2, -0.4, 2.2)
    u = np.array([0.0, 100.5, 319.0])
    v = np.array([0.0, 50.25, 239.0])
    x, y = CAM.unproject(pose, u, v)
    back = CAM.project(pose, (x, y))
    np.testing.assert_allclose(back[0], u, atol=1e-9)
    np.testing.assert_allclose(back[1], v, atol=1e-9)


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.37, -0.21), (-0.5, 0.5)])
def test_antialiased_edges_keep_area_and_subpixel_centroid(offset):
    # shift the patch by a fraction of a pixel; the coverage-weighted centroid follows it
    du, dv = offset
    centre = (2.0 - dv / CAM.fy * 2.0, 2.0 - du / CAM.fx * 2.0)
    r = one_patch(centre=centre, radius=0.05, lighting=QUIET)
    u, v = r.true_centres((2.0, 2.0, 0.0))["red"]
    assert (u, v) == pytest.approx((CAM.cx + du, CAM.cy + dv))
    frame = r.render((2.0, 2.0, 0.0))
    assert luma_centroid(frame) == pytest.approx((u, v), abs=0.01)
    y = frame[: CAM.height].astype(float)
    y_patch = 16 + 0.257 * 170 + 0.504 * 40 + 0.098 * 40
    area = ((np.median(y) - y) / (np.median(y) - y_patch)).clip(0).sum()
    a, b = 0.05 * CAM.fx / 2.0, 0.05 * CAM.fy / 2.0
    assert area == pytest.approx(math.pi * a * b, rel=0.01)


def test_i420_layout_matches_opencv():
    r = one_patch(centre=(2.2, 2.25), lighting=QUIET)  # ahead and left: upper left of the image
    frame = r.render((2.0, 2.0, 0.0))
    assert frame.shape == (CAM.height * 3 // 2, CAM.width) and frame.dtype == np.uint8
    u, v = (round(c) for c in r.true_centres((2.0, 2.0, 0.0))["red"])
    assert u < CAM.cx and v < CAM.cy
    bgr = cv2.cvtColor(frame, cv2.COLOR_YUV2BGR_I420)
    np.testing.assert_allclose(bgr[v, u], (40, 40, 170), atol=3)
    np.testing.assert_allclose(bgr[CAM.height - 5, CAM.width - 5], BACKGROUND[::-1], atol=3)
    # and the other way: OpenCV's conversion of the same colours gives the same Y, U, V
    solid = np.zeros((4, 4, 3), np.uint8)
    solid[:] = (40, 40, 170)
    ref = cv2.cvtColor(solid, cv2.COLOR_BGR2YUV_I420)
    h, w = CAM.height, CAM.width
    assert abs(int(frame[v, u]) - int(ref[0, 0])) <= 1
    u_plane = frame.reshape(-1)[h * w : h * w * 5 // 4].reshape(h // 2, w // 2)
    v_plane = frame.reshape(-1)[h * w * 5 // 4 :].reshape(h // 2, w // 2)
    assert abs(int(u_plane[v // 2, u // 2]) - int(ref[4].reshape(-1)[0])) <= 1
    assert abs(int(v_plane[v // 2, u // 2]) - int(ref[5].reshape(-1)[0])) <= 1


def test_same_seed_same_frames_other_seed_other_noise():
    pose = (2.0, 2.05, 0.3)
    a, b, c = (one_patch(seed=s) for s in (4, 4, 5))
    frames_a = [a.render(pose) for _ in range(3)]
    frames_b = [b.render(pose) for _ in range(3)]
    for fa, fb in zip(frames_a, frames_b, strict=True):
        np.testing.assert_array_equal(fa, fb)
    assert not np.array_equal(frames_a[0], frames_a[1])  # noise differs frame to frame
    assert not np.array_equal(frames_a[0], c.render(pose))


def test_noise_has_the_requested_spread_on_every_plane():
    r = one_patch(centre=(9.0, 9.0))  # nothing in view: flat background
    clean = r.render((2.0, 2.0, 0.0), QUIET).astype(float)
    for std in (2.0, 5.0):
        diff = r.render((2.0, 2.0, 0.0), Lighting(noise_std=std)).astype(float) - clean
        h = CAM.height
        for plane in (diff[:h], diff[h : h + h // 4], diff[h + h // 4 :]):
            assert plane.mean() == pytest.approx(0.0, abs=0.1)
            assert plane.std() == pytest.approx(std, rel=0.08)


def test_gain_and_gradient_scale_the_rgb():
    r = one_patch(centre=(9.0, 9.0))
    pose = (2.0, 2.0, 0.0)
    dim = cv2.cvtColor(r.render(pose, Lighting(gain=0.5, noise_std=0.0)), cv2.COLOR_YUV2BGR_I420)
    np.testing.assert_allclose(dim[100, 100], np.array(BACKGROUND[::-1]) * 0.5, atol=2)
    ramp = cv2.cvtColor(r.render(pose, Lighting(gain=0.6, gradient=(0.3, 0.0), noise_std=0.0)),
                        cv2.COLOR_YUV2BGR_I420).astype(float)
    left, right = ramp[120, 0], ramp[120, CAM.width - 1]
    np.testing.assert_allclose(left, np.array(BACKGROUND[::-1]) * 0.6 * 0.85, atol=2)
    np.testing.assert_allclose(right, np.array(BACKGROUND[::-1]) * 0.6 * 1.15, atol=2)
    # bright light saturates at 255 instead of wrapping round
    glare = cv2.cvtColor(r.render(pose, Lighting(gain=1.6, noise_std=0.0)), cv2.COLOR_YUV2BGR_I420)
    assert glare[100, 100].min() >= 250


def test_sample_patches_take_only_inner_pixels_of_visible_patches():
    patches = [CeilingPatch("red", (2.0, 2.0), 0.1, (170, 40, 40)),
               CeilingPatch("blue", (2.3, 2.1), 0.1, (40, 60, 170)),
               CeilingPatch("green", (9.0, 9.0), 0.1, (40, 150, 60))]
    r = CeilingRenderer(CAM, patches, lighting=QUIET)
    samples = r.sample_patches((2.0, 2.0, 0.0))
    assert set(samples) == {"red", "blue"}
    a = 0.1 * CAM.fx / 2.0
    for name, rgb in (("red", (170, 40, 40)), ("blue", (40, 60, 170))):
        s = samples[name]
        assert s.dtype == np.uint8 and s.shape[1] == 3
        # blocks fully inside a disc with a margin: most of (area / 4) chroma pixels, no edge mix
        assert 0.6 * math.pi * a * a / 4 < len(s) < math.pi * a * a / 4
        solid = np.zeros((2, 2, 3), np.uint8)
        solid[:] = rgb[::-1]
        ref = cv2.cvtColor(solid, cv2.COLOR_BGR2YUV_I420).reshape(-1)[[0, 4, 5]]
        assert np.abs(s.astype(int) - ref).max() <= 1


def test_overlapping_patches_paint_in_order():
    patches = [CeilingPatch("red", (2.0, 2.0), 0.1, (170, 40, 40)),
               CeilingPatch("blue", (2.0, 1.95), 0.1, (40, 60, 170))]
    r = CeilingRenderer(CAM, patches, lighting=QUIET)
    bgr = cv2.cvtColor(r.render((2.0, 2.0, 0.0)), cv2.COLOR_YUV2BGR_I420)
    u, v = (round(c) for c in r.true_centres((2.0, 2.0, 0.0))["blue"])
    np.testing.assert_allclose(bgr[v, u], (170, 60, 40), atol=3)  # the later patch is on top


def test_bad_scenes_are_config_errors():
    with pytest.raises(ConfigError, match="unique"):
        CeilingRenderer(CAM, [CeilingPatch("red", (0, 0), 0.1, (1, 2, 3))] * 2)
    with pytest.raises(ConfigError, match="'red'"):
        CeilingRenderer(CAM, [CeilingPatch("red", (0, 0), 0.0, (1, 2, 3))])
    with pytest.raises(ConfigError, match="even"):
        PinholeCamera(width=321)
    with pytest.raises(ConfigError, match="gain"):
        Lighting(gain=0.0)
