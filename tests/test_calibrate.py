"""Calibration samples from image files, and ``robotctl calibrate`` end to end."""

import math

import cv2
import numpy as np
import pytest

from robotctl.cli import main
from robotctl.errors import CalibrationError
from robotctl.vision import ColourClassifier
from robotctl.vision.calibrate import read_frame, read_mask, samples_in_mask, samples_in_rect
from robotctl.vision.colour import chroma_pixels
from sim_backend.camera import CeilingPatch, CeilingRenderer, Lighting, PinholeCamera

CAM = PinholeCamera()
PATCHES = [
    CeilingPatch("red", (2.0, 2.0), 0.12, (170, 40, 40)),
    CeilingPatch("green", (2.3, 2.1), 0.12, (40, 150, 60)),
    CeilingPatch("blue", (1.7, 1.9), 0.12, (40, 60, 170)),
]
POSE = (2.0, 2.0, 0.2)


@pytest.fixture(scope="module")
def renderer() -> CeilingRenderer:
    return CeilingRenderer(CAM, PATCHES, seed=7)


def write_png(path, frame) -> None:
    if not cv2.imwrite(str(path), cv2.cvtColor(frame, cv2.COLOR_YUV2BGR_I420)):
        raise OSError(f"could not write {path}")


def rect_inside(renderer, pose, name, half=12) -> str:
    """``NAME=X,Y,W,H``: a square well inside the patch (its radius is ~19 px)."""
    u, v = renderer.true_centres(pose)[name]
    return f"{name}={round(u) - half},{round(v) - half},{2 * half},{2 * half}"


def test_read_frame_converts_images_with_opencv(tmp_path):
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "a.png"), bgr)
    np.testing.assert_array_equal(read_frame(tmp_path / "a.png"),
                                  cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420))
    cv2.imwrite(str(tmp_path / "odd.png"), bgr[:47])
    with pytest.raises(CalibrationError, match="odd.png.*even"):
        read_frame(tmp_path / "odd.png")
    (tmp_path / "junk.png").write_bytes(b"no image here")
    with pytest.raises(CalibrationError, match="junk.png"):
        read_frame(tmp_path / "junk.png")
    with pytest.raises(CalibrationError, match="nothere.png"):
        read_frame(tmp_path / "nothere.png")


def test_read_frame_reads_raw_i420_of_the_given_size(tmp_path, renderer):
    frame = renderer.render(POSE)
    frame.tofile(tmp_path / "f.i420")
    np.testing.assert_array_equal(read_frame(tmp_path / "f.i420", (320, 240)), frame)
    with pytest.raises(CalibrationError, match="needs the frame size"):
        read_frame(tmp_path / "f.i420")
    with pytest.raises(CalibrationError, match="115200 bytes"):
        read_frame(tmp_path / "f.i420", (320, 200))


def test_rect_takes_the_chroma_pixels_whose_block_is_inside():
    frame = np.zeros((36, 16), np.uint8)
    u_plane = frame.reshape(-1)[24 * 16 : 24 * 16 + 96].reshape(12, 8)
    u_plane[:] = np.arange(96).reshape(12, 8)
    s = samples_in_rect(frame, (3, 2, 6, 5))  # columns 3..8, rows 2..6
    # whole blocks: chroma columns 2..3 (pixels 4..7), chroma rows 1..2 (pixels 2..5)
    np.testing.assert_array_equal(s[:, 1], [10, 11, 18, 19])
    with pytest.raises(CalibrationError, match="leaves the 16x24 image"):
        samples_in_rect(frame, (10, 0, 8, 4))
    with pytest.raises(CalibrationError, match="no whole 2x2 block"):
        samples_in_rect(frame, (1, 1, 2, 2))


def test_mask_takes_blocks_that_are_wholly_masked(tmp_path):
    rng = np.random.default_rng(1)
    frame = rng.integers(0, 256, (36, 16), dtype=np.uint8)
    mask = np.zeros((24, 16), np.uint8)
    mask[4:8, 6:10] = 255  # blocks (2, 3), (2, 4), (3, 3), (3, 4)
    mask[12, 0] = 255      # a lone pixel: no whole block
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    s = samples_in_mask(frame, read_mask(tmp_path / "m.png"))
    y, u, v = chroma_pixels(frame)
    expect = [(i, j) for i in (2, 3) for j in (3, 4)]
    np.testing.assert_array_equal(s, [(y[i, j], u[i, j], v[i, j]) for i, j in expect])
    with pytest.raises(CalibrationError, match=r"mask is \(10, 10\)"):
        samples_in_mask(frame, np.ones((10, 10)))
    with pytest.raises(CalibrationError, match="no whole 2x2 block"):
        samples_in_mask(frame, mask * (np.arange(16) == 0))


def test_sim_samples_are_the_pixels_chroma_pixels_reads(renderer):
    quiet = Lighting(noise_std=0.0)
    y, u, v = chroma_pixels(renderer.render(POSE, quiet))
    rows = {tuple(p) for p in np.stack([y, u, v], axis=-1).reshape(-1, 3)}
    for s in renderer.sample_patches(POSE, quiet).values():
        assert {tuple(p) for p in s} <= rows


def test_calibrate_command_end_to_end(tmp_path, renderer, capsys):
    # two PNGs at different poses and lighting, one raw I420 frame with a mask, one rect each
    other = (2.05, 1.95, -0.6)
    write_png(tmp_path / "a.png", renderer.render(POSE))
    write_png(tmp_path / "b.png", renderer.render(other, Lighting(gain=0.9)))
    raw = renderer.render(POSE, Lighting(gain=1.1))
    raw.tofile(tmp_path / "c.i420")
    mask = np.zeros((CAM.height, CAM.width), np.uint8)
    u, v = renderer.true_centres(POSE)["blue"]
    cv2.circle(mask, (round(u), round(v)), 14, 255, -1)
    cv2.imwrite(str(tmp_path / "blue_mask.png"), mask)
    out = tmp_path / "colours.npz"
    args = ["calibrate", "--image", str(tmp_path / "a.png")]
    args += [f"--rect={rect_inside(renderer, POSE, n)}" for n in ("red", "green", "blue")]
    args += ["--image", str(tmp_path / "b.png")]
    args += [f"--rect={rect_inside(renderer, other, n)}" for n in ("red", "green", "blue")]
    args += ["--image", str(tmp_path / "c.i420"), "--size", "320x240",
             "--mask", f"blue={tmp_path / 'blue_mask.png'}", "--out", str(out)]
    assert main(args) == 0
    report = capsys.readouterr().out
    assert "blue: " in report and "3 region(s)" in report and str(out) in report

    clf = ColourClassifier.load(out)
    assert clf.names == ("red", "green", "blue")
    pose = (1.98, 2.03, 1.3)
    found = clf.centroids(renderer.render(pose))
    for name, (u, v) in renderer.true_centres(pose).items():
        assert found[name] is not None
        assert math.hypot(found[name][0] - u, found[name][1] - v) < 1.0, name


@pytest.mark.parametrize(("extra", "message"), [
    (["--image", "{tmp}/missing.png", "--rect", "red=1,1,8,8"], "missing.png: no such image"),
    (["--image", "{tmp}/a.png", "--rect", "red=300,200,40,40"], "a.png: --rect red=300,200,40,40"),
    (["--image", "{tmp}/a.png", "--rect", "red=1,2,3"], "expected NAME=X,Y,W,H"),
    (["--rect", "red=1,1,8,8", "--image", "{tmp}/a.png"], "before it"),
    (["--image", "{tmp}/a.png", "--mask", "red={tmp}/nomask.png"], "nomask.png: no such mask"),
    (["--image", "{tmp}/a.png"], "nothing to calibrate"),
    (["--image", "{tmp}/a.png", "--rect", "red=1,1,4,4"], "at least 20 are needed"),
    (["--image", "{tmp}/a.png", "--size", "big", "--rect", "red=1,1,8,8"], "--size 'big'"),
])
def test_calibrate_command_bad_input_is_one_line_and_exit_1(tmp_path, renderer, capsys, extra,
                                                            message):
    write_png(tmp_path / "a.png", renderer.render(POSE))
    argv = ["calibrate", *(a.format(tmp=tmp_path) for a in extra), "--out", str(tmp_path / "o.npz")]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("robotctl calibrate: error: ") and "\n" not in err
    assert message in err
    assert not (tmp_path / "o.npz").exists()
