"""robotctl.vision.cameras with real files: PNG/JPEG folders, raw I420, an MJPG video."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from drivers.base import Frame
from robotctl.errors import ConfigError, DriverError, DriverNotFound, RobotctlError
from robotctl.vision.cameras import (
    OpenCVCamera,
    Picamera2Camera,
    ReplayCamera,
    check_size,
    open_camera,
    repack_i420,
)

W, H = 64, 48


def scene(i: int, width: int = W, height: int = H) -> np.ndarray:
    """A smooth BGR picture (compresses well) with a bright block that moves with ``i``."""
    yy, xx = np.mgrid[0:height, 0:width]
    bgr = np.stack([xx * 255 // width, yy * 255 // height, (xx + yy + 40 * i) % 256], axis=-1)
    bgr = bgr.astype(np.uint8)
    bgr[8 : 8 + height // 3, 4 + 6 * i : 4 + 6 * i + width // 4] = (30, 200, 250)
    return bgr


def i420(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)


def mean_abs(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a.astype(int) - b.astype(int)).mean())


def write_video(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> None:
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    if not writer.isOpened():
        raise RuntimeError("OpenCV cannot write MJPG here")
    for f in frames:
        writer.write(f)
    writer.release()


# -- replay: images -------------------------------------------------------------------------------
def test_a_png_folder_replays_exactly_in_name_order(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    frames = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(3)]
    for i in reversed(range(3)):  # written last-first: the order must come from the names
        cv2.imwrite(str(tmp_path / f"frame-{i:03d}.png"), frames[i])
    (tmp_path / "notes.txt").write_text("not a frame")
    with ReplayCamera(tmp_path) as cam:
        for i, bgr in enumerate(frames):
            assert cam.preview() is None  # a view's live frame never uses up a recorded one
            frame = cam.capture()
            assert isinstance(frame, Frame) and frame.data.shape == (H * 3 // 2, W)
            assert np.array_equal(frame.data, i420(bgr))
            assert frame.timestamp_s == pytest.approx(i / 30)
        with pytest.raises(DriverError, match="end of the recording after 3 frames"):
            cam.capture()


def test_loop_starts_again_and_time_keeps_running(tmp_path: Path) -> None:
    for i in range(2):
        cv2.imwrite(str(tmp_path / f"{i}.png"), scene(i))
    with ReplayCamera(tmp_path, loop=True, fps=5) as cam:
        frames = [cam.capture() for _ in range(5)]
    assert [f.timestamp_s for f in frames] == pytest.approx([0, 0.2, 0.4, 0.6, 0.8])
    assert np.array_equal(frames[2].data, frames[0].data)
    assert np.array_equal(frames[3].data, frames[1].data)
    assert not np.array_equal(frames[0].data, frames[1].data)


def test_jpeg_frames_are_resized_to_the_size_asked(tmp_path: Path) -> None:
    for i in range(2):
        cv2.imwrite(str(tmp_path / f"{i}.jpg"), scene(i), [cv2.IMWRITE_JPEG_QUALITY, 95])
    with ReplayCamera(tmp_path, size=(32, 24)) as cam:
        for i in range(2):
            frame = cam.capture()
            assert (frame.width, frame.height) == (32, 24)
            expected = i420(cv2.resize(scene(i), (32, 24), interpolation=cv2.INTER_AREA))
            assert mean_abs(frame.data, expected) < 3.0


def test_an_image_of_a_size_i420_cannot_hold_needs_a_size(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "odd.png"), scene(0, 63, 48))
    with ReplayCamera(tmp_path) as cam, pytest.raises(DriverError, match="odd.png is 63x48"):
        cam.capture()
    with ReplayCamera(tmp_path, size=(32, 24)) as cam:
        assert cam.capture().data.shape == (36, 32)


def test_an_unreadable_image_is_a_driver_error_naming_it(tmp_path: Path) -> None:
    (tmp_path / "broken.png").write_bytes(b"\x89PNG not really")
    with ReplayCamera(tmp_path) as cam, pytest.raises(DriverError, match="broken.png"):
        cam.capture()


# -- replay: raw I420 -----------------------------------------------------------------------------
def test_raw_i420_files_replay_byte_for_byte(tmp_path: Path) -> None:
    frames = [i420(scene(i)) for i in range(3)]
    (tmp_path / "a.i420").write_bytes(frames[0].tobytes() + frames[1].tobytes())  # two frames
    (tmp_path / "b.yuv").write_bytes(frames[2].tobytes())
    with ReplayCamera(tmp_path, size=(W, H)) as folder:
        for expected in frames:
            assert np.array_equal(folder.capture().data, expected)
    with ReplayCamera(tmp_path / "a.i420", size=(W, H)) as stream:
        assert np.array_equal(stream.capture().data, frames[0])
        assert np.array_equal(stream.capture().data, frames[1])
        with pytest.raises(DriverError, match="end of the recording after 2 frames"):
            stream.capture()


def test_raw_frames_need_a_size_that_fits_the_file(tmp_path: Path) -> None:
    raw = tmp_path / "x.i420"
    raw.write_bytes(bytes(W * H * 3 // 2 + 1))
    with pytest.raises(ConfigError, match=r"x.i420 needs size=\(width, height\)"):
        ReplayCamera(raw)
    with pytest.raises(ConfigError, match="x.i420 holds 4609 bytes, not a whole number"):
        ReplayCamera(raw, size=(W, H))


# -- replay: video --------------------------------------------------------------------------------
def test_a_video_replays_approximately_at_its_frame_rate(tmp_path: Path) -> None:
    video = tmp_path / "run.avi"
    originals = [scene(i) for i in range(5)]
    write_video(video, originals, fps=10)
    with ReplayCamera(video) as cam:
        frames = [cam.capture() for _ in range(5)]
        with pytest.raises(DriverError, match="end of the recording after 5 frames"):
            cam.capture()
    for frame, bgr in zip(frames, originals, strict=True):
        assert frame.data.shape == (H * 3 // 2, W)
        assert mean_abs(frame.data, i420(bgr)) < 6.0
    # the frames differ where the block moved: the decoder really followed the video
    codec_error = mean_abs(frames[0].data, i420(originals[0]))
    assert mean_abs(frames[0].data, frames[4].data) > 2 * codec_error
    assert [f.timestamp_s for f in frames] == pytest.approx([0, 0.1, 0.2, 0.3, 0.4])


def test_a_looping_video_rewinds(tmp_path: Path) -> None:
    video = tmp_path / "run.avi"
    write_video(video, [scene(i) for i in range(3)])
    with ReplayCamera(video, loop=True) as cam:
        first = [cam.capture().data for _ in range(3)]
        again = cam.capture().data
    assert np.array_equal(again, first[0])


def test_a_file_opencv_cannot_decode_is_a_driver_error(tmp_path: Path) -> None:
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"RIFF nothing here")
    with pytest.raises(DriverError, match="not a video OpenCV can decode"):
        ReplayCamera(junk)


def test_missing_and_empty_recordings_are_driver_not_found(tmp_path: Path) -> None:
    with pytest.raises(DriverNotFound, match=f"replay:{tmp_path}/gone: no such file"):
        ReplayCamera(tmp_path / "gone")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DriverNotFound, match="no frames"):
        ReplayCamera(tmp_path / "empty")


# -- OpenCVCamera ---------------------------------------------------------------------------------
def test_opencv_camera_converts_resizes_and_reports_a_failed_grab(tmp_path: Path) -> None:
    # no V4L2 device here: a video file is opened by the same cv2.VideoCapture path
    video = tmp_path / "cam.avi"
    write_video(video, [scene(i) for i in range(2)])
    with OpenCVCamera(str(video), width=32, height=24) as cam:
        frame = cam.capture()
        assert frame.data.shape == (36, 32) and frame.timestamp_s > 0
        expected = i420(cv2.resize(scene(0), (32, 24), interpolation=cv2.INTER_AREA))
        assert mean_abs(frame.data, expected) < 6.0
        cam.capture()
        with pytest.raises(DriverError, match=f"camera {video}: frame grab failed"):
            cam.capture()


def test_a_missing_opencv_device_is_driver_not_found_naming_it() -> None:
    with pytest.raises(DriverNotFound, match="camera /dev/video-none: no such device"):
        OpenCVCamera("/dev/video-none")
    with pytest.raises(DriverNotFound, match="camera 63: cannot be opened"):
        OpenCVCamera(63)


@pytest.mark.parametrize(("width", "height"), [(321, 240), (320, 242), (0, 240), (320, -4)])
def test_sizes_i420_cannot_hold_are_config_errors(width: int, height: int) -> None:
    with pytest.raises(ConfigError, match=f"camera size {width}x{height}"):
        check_size(width, height)
    with pytest.raises(ConfigError):
        OpenCVCamera("/dev/video-none", width, height)


# -- the close protocol ---------------------------------------------------------------------------
def test_close_is_idempotent_and_capture_after_close_fails(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "0.png"), scene(0))
    cam = ReplayCamera(tmp_path)
    cam.close()
    cam.close()
    assert cam.closed and repr(cam) == f"<ReplayCamera replay:{tmp_path} closed>"
    with pytest.raises(DriverError, match="camera is closed"):
        cam.capture()


# -- Picamera2 ------------------------------------------------------------------------------------
def test_picamera2_without_the_package_says_which_extra_to_install(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setitem(sys.modules, "picamera2", None)  # import picamera2 -> ImportError
    with pytest.raises(RobotctlError, match=r"pip install robotctl\[pi\]"):
        Picamera2Camera()
    with pytest.raises(RobotctlError, match=r"pip install robotctl\[pi\]"):
        open_camera("picamera2")


def test_repack_i420_drops_stride_padding() -> None:
    w, h, stride = 6, 8, 10
    packed = np.arange(w * h * 3 // 2, dtype=np.uint8).reshape(h * 3 // 2, w)
    y = packed[:h]
    chroma = packed[h:].reshape(-1)
    u = chroma[: w * h // 4].reshape(h // 2, w // 2)
    v = chroma[w * h // 4 :].reshape(h // 2, w // 2)
    padded = np.full((h * 3 // 2, stride), 255, np.uint8)  # what a strided buffer looks like
    padded[:h, :w] = y
    flat = padded[h:].reshape(-1)
    for plane, start in ((u, 0), (v, (h // 2) * (stride // 2))):
        rows = flat[start : start + (h // 2) * (stride // 2)].reshape(h // 2, stride // 2)
        rows[:, : w // 2] = plane
    assert np.array_equal(repack_i420(padded, w, h), packed)
    assert repack_i420(packed, w, h) is packed


# -- open_camera ----------------------------------------------------------------------------------
def test_open_camera_specs(tmp_path: Path) -> None:
    cv2.imwrite(str(tmp_path / "0.png"), scene(0))
    with open_camera(f"replay:{tmp_path}", width=32, height=24) as cam:
        assert isinstance(cam, ReplayCamera) and cam.capture().data.shape == (36, 32)
    with pytest.raises(DriverNotFound, match="camera /dev/video-none"):
        open_camera("opencv:/dev/video-none")
    with pytest.raises(DriverNotFound, match="camera 63: cannot be opened"):
        open_camera("opencv:63")


@pytest.mark.parametrize("spec", ["", "bogus", "opencv", "opencv:", "replay:", "picamera3", "sim"])
def test_open_camera_rejects_unknown_specs(spec: str) -> None:
    with pytest.raises(ConfigError, match=f"camera {spec!r}" if spec != "sim" else "sim://"):
        open_camera(spec)
