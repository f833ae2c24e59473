"""Calibration samples from image files, and ``robotctl calibrate`` end to end."""

import math
import os

import cv2
import numpy as np
import pytest

from robotctl.cli import main
from robotctl.errors import CalibrationError
from robotctl.vision import ColourClassifier
from robotctl.vision.calibrate import (
    SPLIT_LIMIT,
    check_one_colour,
    read_frame,
    read_mask,
    samples_in_mask,
    samples_in_rect,
    two_colour_split,
)
from robotctl.vision.colour import chroma_pixels
from sim_backend.camera import CeilingPatch, CeilingRenderer, Lighting, PinholeCamera
from sim_backend.scenarios import SCENARIOS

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


# -- refusals: --out, samples of two colours, raw frames of the wrong size -----------------------
SCENE = SCENARIOS["colours"]
SCENE_NAMES = tuple(p.name for p in SCENE.patches)


@pytest.fixture(scope="module")
def scene() -> CeilingRenderer:
    return CeilingRenderer(SCENE.camera, SCENE.patches, seed=3)


def calibrate_fails(argv, capsys) -> str:
    """Run ``robotctl calibrate argv``; it must exit 1 with one line on stderr, returned."""
    assert main(["calibrate", *map(str, argv)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("robotctl calibrate: error: ") and "\n" not in err
    return err


def rect_samples(renderer, pose, name, lighting=None, half=12) -> np.ndarray:
    u, v = renderer.true_centres(pose)[name]
    frame = renderer.render(pose, lighting)
    return samples_in_rect(frame, (round(u) - half, round(v) - half, 2 * half, 2 * half))


@pytest.mark.parametrize("how", ["same", "dotted", "symlink", "hardlink", "mask"])
def test_calibrate_refuses_to_overwrite_an_input(tmp_path, renderer, capsys, how, monkeypatch):
    write_png(tmp_path / "a.png", renderer.render(POSE))
    mask = np.zeros((CAM.height, CAM.width), np.uint8)
    mask[100:140, 140:180] = 255
    cv2.imwrite(str(tmp_path / "m.png"), mask)
    before = {p: p.read_bytes() for p in (tmp_path / "a.png", tmp_path / "m.png")}
    monkeypatch.chdir(tmp_path)
    out = {"same": "a.png", "dotted": f"../{tmp_path.name}/a.png", "symlink": "link.png",
           "hardlink": "hard.png", "mask": "m.png"}[how]
    if how == "symlink":
        (tmp_path / "link.png").symlink_to(tmp_path / "a.png")
    if how == "hardlink":
        os.link(tmp_path / "a.png", tmp_path / "hard.png")
    err = calibrate_fails(["--image", "a.png", f"--rect={rect_inside(renderer, POSE, 'red')}",
                           "--mask", "red=m.png", "--out", out], capsys)
    named = "m.png" if how == "mask" else "a.png"
    assert f"--out {out}: is the input {named}" in err
    assert {p: p.read_bytes() for p in before} == before


def test_calibrate_refuses_out_in_a_missing_folder_before_reading(tmp_path, renderer, capsys):
    write_png(tmp_path / "a.png", renderer.render(POSE))
    out = tmp_path / "typo" / "colours.npz"
    rect = f"--rect={rect_inside(renderer, POSE, 'red')}"
    err = calibrate_fails(["--image", tmp_path / "a.png", rect, "--out", out], capsys)
    assert f"folder {tmp_path / 'typo'} does not exist" in err
    assert not (tmp_path / "typo").exists()
    # checked before any image is read
    err = calibrate_fails(["--image", tmp_path / "missing.png", rect, "--out", out], capsys)
    assert "typo does not exist" in err
    err = calibrate_fails(["--image", tmp_path / "a.png", rect, "--out", tmp_path], capsys)
    assert "is a folder" in err


def test_two_colours_under_one_name_are_refused_naming_the_regions(tmp_path, scene, capsys):
    pose = SCENE.start
    write_png(tmp_path / "a.png", scene.render(pose))
    red, green = (rect_inside(scene, pose, n) for n in ("red", "green"))
    green_as_red = "red=" + green.split("=")[1]
    err = calibrate_fails(["--image", tmp_path / "a.png", f"--rect={red}",
                           f"--rect={green_as_red}", "--out", tmp_path / "o.npz"], capsys)
    assert "colour 'red': the samples hold two colours" in err
    assert f"--rect {red} is the first" in err and f"--rect {green_as_red} the second" in err
    assert "one colour per name" in err
    # one rectangle over the red and the green patch (and the ceiling between them)
    (ur, vr), (ug, vg) = (scene.true_centres(pose)[n] for n in ("red", "green"))
    x0, y0 = round(min(ur, ug)) - 8, round(min(vr, vg)) - 8
    both = f"red={x0},{y0},{round(abs(ur - ug)) + 16},{round(abs(vr - vg)) + 16}"
    err = calibrate_fails(["--image", tmp_path / "a.png", f"--rect={both}",
                           "--out", tmp_path / "o.npz"], capsys)
    assert "colour 'red': the samples hold two colours" in err and f"{both} covers both" in err
    assert not (tmp_path / "o.npz").exists()


def test_every_pair_of_scene_colours_is_two_colours(scene):
    pose = SCENE.start
    samples = {n: rect_samples(scene, pose, n) for n in SCENE_NAMES}
    for i, a in enumerate(SCENE_NAMES):
        for b in SCENE_NAMES[i + 1:]:
            _, _, separation = two_colour_split(np.concatenate([samples[a], samples[b]]))
            assert separation > 1.5 * SPLIT_LIMIT, (a, b)
            with pytest.raises(CalibrationError, match=f"colour '{a}'.*two colours"):
                check_one_colour(a, [("x", samples[a]), ("y", samples[b])])
    # a square half off the patch: a quarter of it is ceiling
    u, v = scene.true_centres(pose)["red"]
    rect = (round(u) - 2, round(v) - 12, 24, 24)
    with pytest.raises(CalibrationError, match=r"grey s 0\.\d\d .*covers both"):
        check_one_colour("red", [("half off", samples_in_rect(scene.render(pose), rect))])


@pytest.mark.parametrize(("gains", "noise"), [((0.85, 1.15), 2.0), ((0.6, 1.3), 2.0),
                                              ((0.4, 0.4), 6.0)])
def test_one_colour_under_different_lighting_is_accepted(scene, gains, noise):
    poses = scene.poses_in_view(2, np.random.default_rng(5), around=(2.0, 2.0))
    for name in SCENE_NAMES:
        regions = [(f"gain {g}", rect_samples(scene, p, name, Lighting(gain=g, noise_std=noise)))
                   for p, g in zip(poses, gains, strict=True)]
        check_one_colour(name, regions)
        _, _, separation = two_colour_split(np.concatenate([s for _, s in regions]))
        assert separation < SPLIT_LIMIT / 1.5, name


def test_calibrate_accepts_one_colour_at_gains_085_and_115(tmp_path, scene, capsys):
    poses = scene.poses_in_view(2, np.random.default_rng(5), around=(2.0, 2.0))
    argv = []
    for i, (pose, gain) in enumerate(zip(poses, (0.85, 1.15), strict=True)):
        write_png(tmp_path / f"{i}.png", scene.render(pose, Lighting(gain=gain)))
        argv += ["--image", tmp_path / f"{i}.png"]
        argv += [f"--rect={rect_inside(scene, pose, n)}" for n in SCENE_NAMES]
    assert main(["calibrate", *map(str, argv), "--out", str(tmp_path / "o.npz")]) == 0
    assert ColourClassifier.load(tmp_path / "o.npz").names == SCENE_NAMES
    assert "2 region(s)" in capsys.readouterr().out


def test_raw_frame_of_transposed_size_is_refused(tmp_path, scene, capsys):
    frame = scene.render(SCENE.start)
    frame.tofile(tmp_path / "f.i420")
    with pytest.raises(CalibrationError, match=r"f\.i420: read as 240x320, the rows do not line "
                       r"up .*; is --size 240x320 right\? \(the bytes line up as a 320x240"):
        read_frame(tmp_path / "f.i420", (240, 320))
    with pytest.raises(CalibrationError, match="is --size 160x480 right"):
        read_frame(tmp_path / "f.i420", (160, 480))
    np.testing.assert_array_equal(read_frame(tmp_path / "f.i420", (320, 240)), frame)
    # a frame without structure cannot tell a layout, and has nothing to mix up
    np.full(frame.size, 128, np.uint8).tofile(tmp_path / "flat.yuv")
    assert read_frame(tmp_path / "flat.yuv", (240, 320)).shape == (480, 240)
    red = rect_inside(scene, SCENE.start, "red")
    err = calibrate_fails(["--image", tmp_path / "f.i420", "--size", "240x320", f"--rect={red}",
                           "--out", tmp_path / "o.npz"], capsys)
    assert "f.i420: read as 240x320" in err and "is --size 240x320 right?" in err


def test_calibrate_help_says_what_it_does_with_an_example(capsys):
    with pytest.raises(SystemExit) as e:
        main(["calibrate", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "build a colour classifier" in out and "example: robotctl calibrate --image" in out
