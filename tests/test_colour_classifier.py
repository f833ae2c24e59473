"""ColourClassifier: LUT vs direct rule, circular hue, centroids under new lighting, files."""

import math

import cv2
import numpy as np
import pytest

from drivers.base import Frame
from robotctl.common.atomic_files import save_npz
from robotctl.errors import CalibrationError
from robotctl.vision import ColourClassifier
from robotctl.vision.colour import chroma_pixels, yuv_to_hsv
from robotctl.vision.lut import cell_representatives
from sim_backend.camera import CeilingRenderer, Lighting
from sim_backend.scenarios import SCENARIOS

SCENE = SCENARIOS["colours"]
CAM = SCENE.camera
PATCHES = SCENE.patches
NAMES = tuple(p.name for p in PATCHES)


def poses_in_view(renderer: CeilingRenderer, n: int, seed: int) -> list[tuple[float, float, float]]:
    """``n`` random poses from which every patch is wholly inside the image."""
    return renderer.poses_in_view(n, np.random.default_rng(seed), around=(2.0, 2.0))


def calibration_samples(renderer: CeilingRenderer) -> dict[str, np.ndarray]:
    """Samples at about the default lighting: gains 0.9..1.1, gradients up to 0.1, six poses."""
    lights = [Lighting(gain=g, gradient=gr) for g in (0.9, 1.0, 1.1)
              for gr in ((0.0, 0.0), (0.1, -0.1), (-0.1, 0.1))]
    parts: dict[str, list[np.ndarray]] = {}
    for pose in poses_in_view(renderer, 6, seed=1):
        for light in lights:
            for name, s in renderer.sample_patches(pose, light).items():
                parts.setdefault(name, []).append(s)
    return {name: np.concatenate(p) for name, p in parts.items()}


@pytest.fixture(scope="module")
def renderer() -> CeilingRenderer:
    return CeilingRenderer(CAM, PATCHES, seed=3)


@pytest.fixture(scope="module")
def clf(renderer) -> ColourClassifier:
    return ColourClassifier.fit(calibration_samples(renderer), threshold=3.0)


def frame_of_pixels(yuv: np.ndarray) -> np.ndarray:
    """An I420 frame whose chroma pixels are exactly ``yuv`` (N, 3): each 2x2 Y block uniform."""
    n = len(yuv)
    hc, wc = 64, -(-n // 64)
    grid = np.zeros((hc * wc, 3), np.uint8)
    grid[:n] = yuv
    grid = grid.reshape(hc, wc, 3)
    y = np.repeat(np.repeat(grid[..., 0], 2, axis=0), 2, axis=1)
    return np.concatenate([y, grid[..., 1].reshape(-1, 2 * wc), grid[..., 2].reshape(-1, 2 * wc)])


def lut_answer(clf: ColourClassifier, yuv: np.ndarray) -> np.ndarray:
    return clf.classify(frame_of_pixels(yuv)).reshape(-1)[: len(yuv)]


def test_chroma_pixels_are_the_rounded_2x2_luma_mean():
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (90, 80), dtype=np.uint8)
    y, u, v = chroma_pixels(frame)
    s = frame[:60].astype(int).reshape(30, 2, 40, 2).sum(axis=(1, 3))
    np.testing.assert_array_equal(y, (s + 2) >> 2)
    np.testing.assert_array_equal(u, frame.reshape(-1)[4800:6000].reshape(30, 40))
    np.testing.assert_array_equal(v, frame.reshape(-1)[6000:].reshape(30, 40))


def test_yuv_to_hsv_matches_opencv(renderer):
    rng = np.random.default_rng(1)
    bgr = rng.integers(0, 256, (1000, 1, 3), dtype=np.uint8)
    rgb = bgr[:, 0, ::-1].astype(float)
    yuv = rgb @ np.array([[0.257, 0.504, 0.098], [-0.148, -0.291, 0.439],
                          [0.439, -0.368, -0.071]]).T + (16, 128, 128)
    ours = yuv_to_hsv(yuv)
    ref = cv2.cvtColor(bgr.astype(np.float32) / 255, cv2.COLOR_BGR2HSV)[:, 0].astype(float)
    saturated = ref[:, 1] > 0.2
    hue_diff = (ours[:, 0] - np.radians(ref[:, 0]) + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(hue_diff[saturated], 0, atol=1e-4)
    np.testing.assert_allclose(ours[:, 1:], ref[:, 1:], atol=1e-4)


def test_lut_equals_the_rule_at_cell_representatives_and_off_them_only_on_boundaries(clf):
    rng = np.random.default_rng(2)
    near = np.concatenate([m.astype(int) for m in calibration_samples(
        CeilingRenderer(CAM, PATCHES, seed=9)).values()])
    jitter = rng.integers(-24, 25, (20000, 3))
    pixels = np.concatenate([
        rng.integers(0, 256, (20000, 3)),
        np.clip(near[rng.integers(0, len(near), 20000)] + jitter, 0, 255),
    ]).astype(np.uint8)
    table = lut_answer(clf, pixels)
    exact = clf.classify_exact(pixels)
    # 1. the table is the rule evaluated at each pixel's cell representative, exactly
    np.testing.assert_array_equal(table, clf.classify_exact(cell_representatives(pixels)))
    # 2. where it differs from the rule at the pixel itself, a decision boundary crosses the cell
    wrong = np.flatnonzero(table != exact)
    offsets = np.stack(np.meshgrid(*[np.arange(4)] * 3, indexing="ij"), -1).reshape(-1, 3)
    for i in wrong:
        cell = (pixels[i].astype(int) >> 2 << 2) + offsets  # all 64 camera values of the cell
        assert len(np.unique(clf.classify_exact(cell))) > 1, pixels[i]
    # the check has teeth: plenty of in-class pixels, and the table is right almost everywhere
    for bit in range(len(NAMES)):
        assert ((exact >> bit) & 1).sum() > 200
    assert 0 < len(wrong) < 0.05 * len(pixels)


def hsv_blocks(hues_deg, sat=0.7, val=0.6) -> np.ndarray:
    """Chroma-pixel samples (N, 3) of colours with these hues, through OpenCV's I420 conversion."""
    hsv = np.zeros((2, 2 * len(hues_deg), 3), np.float32)
    hsv[..., 0] = np.repeat(np.asarray(hues_deg, np.float32) % 360, 2)[None, :]
    hsv[..., 1] = np.repeat(np.broadcast_to(sat, len(hues_deg)), 2)[None, :]
    hsv[..., 2] = val
    bgr = np.rint(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR) * 255).astype(np.uint8)
    y, u, v = chroma_pixels(cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420))
    return np.stack([y[0], u[0], v[0]], axis=1)


def test_red_around_zero_degrees_accepts_355_and_5_and_rejects_180():
    rng = np.random.default_rng(3)
    hues = rng.uniform(-12, 12, 300)  # straddles 0/360
    samples = hsv_blocks(hues, sat=rng.uniform(0.65, 0.75, 300), val=0.6)
    clf = ColourClassifier.fit({"red": samples})
    mean_hue = math.degrees(clf.models[0].mean[0])
    assert min(mean_hue, 360 - mean_hue) < 2  # circular mean: near 0, not near 180
    probe = hsv_blocks([355, 5, 180, 90, 270])
    np.testing.assert_array_equal(clf.classify_exact(probe), [1, 1, 0, 0, 0])
    np.testing.assert_array_equal(lut_answer(clf, probe), [1, 1, 0, 0, 0])


def test_centroids_under_lighting_the_calibration_never_saw(clf, renderer):
    errors = []
    for gain in (0.75, 1.25):
        for gradient in ((0.3, 0.2), (-0.3, 0.2), (0.2, -0.3)):
            light = Lighting(gain=gain, gradient=gradient)
            for pose in poses_in_view(renderer, 8, seed=int(gain * 100) + len(errors)):
                found = clf.centroids(renderer.render(pose, light))
                for name, (u, v) in renderer.true_centres(pose).items():
                    assert found[name] is not None, (name, gain, gradient, pose)
                    errors.append(math.hypot(found[name][0] - u, found[name][1] - v))
    errors = np.array(errors)
    assert len(errors) == 2 * 3 * 8 * 5
    assert errors.mean() <= 0.5
    assert errors.max() <= 1.5


def test_centroids_report_none_for_absent_or_tiny_colours(clf, renderer):
    pose = poses_in_view(renderer, 1, seed=4)[0]
    far = CeilingRenderer(CAM, [p for p in PATCHES if p.name != "blue"], seed=3)
    found = clf.centroids(far.render(pose))
    assert found["blue"] is None
    assert all(found[n] is not None for n in NAMES if n != "blue")
    pixels = (clf.classify(far.render(pose)) & 1).sum()  # the red patch's chroma pixels
    strict = ColourClassifier(clf.models, clf.threshold, min_pixels=int(pixels) + 50)
    assert strict.centroids(far.render(pose))["red"] is None


def test_classify_takes_frames_and_arrays_and_rejects_other_shapes(clf, renderer):
    data = renderer.render((2.0, 2.0, 0.0))
    bits = clf.classify(data)
    assert bits.shape == (CAM.height // 2, CAM.width // 2) and bits.dtype == np.uint8
    np.testing.assert_array_equal(clf.classify(Frame(data)), bits)
    assert set(np.unique(bits)) <= {0, 1, 2, 4, 8, 16}
    with pytest.raises(CalibrationError, match="I420"):
        clf.classify(np.zeros((240, 320), np.uint8)[:, :319])
    with pytest.raises(CalibrationError, match="I420"):
        clf.classify(np.zeros((360, 320), np.float32))


def test_fit_rejects_unusable_samples():
    good = hsv_blocks(np.linspace(-5, 5, 40))
    with pytest.raises(CalibrationError, match="'red'.*at least"):
        ColourClassifier.fit({"red": good[:5]})
    with pytest.raises(CalibrationError, match="NaN"):
        ColourClassifier.fit({"red": np.where(np.arange(120).reshape(40, 3) == 7, np.nan, good)})
    with pytest.raises(CalibrationError, match=r"\(N, 3\)"):
        ColourClassifier.fit({"red": good[:, :2]})
    with pytest.raises(CalibrationError, match=r"\[0, 255\]"):
        ColourClassifier.fit({"red": good.astype(int) + 300})
    with pytest.raises(CalibrationError, match="1 to 8"):
        ColourClassifier.fit({f"c{i}": good for i in range(9)})
    with pytest.raises(CalibrationError, match="1 to 8"):
        ColourClassifier.fit({})
    with pytest.raises(CalibrationError, match="threshold"):
        ColourClassifier.fit({"red": good}, threshold=-1.0)


def test_save_load_round_trip(clf, renderer, tmp_path):
    path = tmp_path / "colours.npz"
    clf.save(path)
    back = ColourClassifier.load(path)
    assert back.names == clf.names
    assert (back.threshold, back.min_pixels) == (clf.threshold, clf.min_pixels)
    np.testing.assert_array_equal(back.lut, clf.lut)
    frame = renderer.render((2.0, 2.0, 0.5))
    assert back.centroids(frame) == clf.centroids(frame)


def test_corrupt_truncated_missing_or_foreign_files_name_the_path(clf, tmp_path):
    path = tmp_path / "colours.npz"
    clf.save(path)
    whole = path.read_bytes()
    path.write_bytes(whole[: len(whole) // 2])
    with pytest.raises(CalibrationError, match="colours.npz"):
        ColourClassifier.load(path)
    path.write_bytes(b"not a zip file at all")
    with pytest.raises(CalibrationError, match="colours.npz"):
        ColourClassifier.load(path)
    with pytest.raises(CalibrationError, match="missing.npz"):
        ColourClassifier.load(tmp_path / "missing.npz")
    other = tmp_path / "q.npz"
    save_npz(other, "wirefit", {"w": np.zeros(3)}, {})
    with pytest.raises(CalibrationError, match="q.npz.*colour-classifier"):
        ColourClassifier.load(other)
    broken = tmp_path / "broken.npz"
    save_npz(broken, "colour-classifier", {"means": np.zeros((2, 3)), "covs": np.zeros((2, 3, 3))},
             {"names": ["a", "b"], "threshold": 3.0, "min_pixels": 10})
    with pytest.raises(CalibrationError, match="broken.npz"):
        ColourClassifier.load(broken)
