"""Real and recorded cameras behind the simulator's interface: ``capture() -> Frame``, ``close()``.

* :class:`OpenCVCamera`: a V4L2 device (index or path) through ``cv2.VideoCapture``;
* :class:`Picamera2Camera`: the Raspberry Pi camera (``pip install robotctl[pi]``; picamera2 is
  imported only when one is constructed);
* :class:`ReplayCamera`: recorded frames, for repeatable runs: a folder of PNG/JPEG images or raw
  I420 files (``.i420``/``.yuv``, one or more frames each; sorted by file name), a raw I420 file, or
  a video file;
* :func:`open_camera`: ``"opencv:0"``, ``"opencv:/dev/video0"``, ``"picamera2"``,
  ``"replay:<path>"``.

Frames are ``(H*3//2, W)`` uint8 I420 (BT.601, as ``cv2.COLOR_BGR2YUV_I420``) at the camera's
size; a source delivering another size is resized (area interpolation). Sizes need an even width
and a height divisible by 4 (whole rows for the U and V planes). ``timestamp_s`` is
``time.monotonic()`` when a live frame arrived, and frame number / fps for a replay.

Errors: a missing device or file is DriverNotFound; a failed grab, an unreadable frame or the end
of a replay is DriverError; a bad size or spec is ConfigError; use after ``close()`` is DriverError.
``close()`` is idempotent; cameras are context managers.
"""

from __future__ import annotations

import os
import time
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Self

import cv2
import numpy as np

from drivers.base import Camera, Frame
from robotctl.errors import ConfigError, DriverError, DriverNotFound, RobotctlError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
RAW_SUFFIXES = (".i420", ".yuv")


def check_size(width: int, height: int) -> None:
    """Raise ConfigError unless ``width`` x ``height`` pixels can hold an I420 frame."""
    if width <= 0 or height <= 0 or width % 2 or height % 4:
        raise ConfigError(
            f"camera size {width}x{height}: width must be even and height a multiple of 4"
        )


def bgr_to_i420(bgr: np.ndarray, width: int, height: int) -> np.ndarray:
    """A BGR image, resized to ``width`` x ``height`` if it is another size, as I420."""
    if bgr.shape[:2] != (height, width):
        bgr = cv2.resize(bgr, (width, height), interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV_I420)


def repack_i420(array: np.ndarray, width: int, height: int) -> np.ndarray:
    """I420 rows padded to a stride (``(H*3//2, stride)``, U/V rows at stride/2) -> packed I420."""
    stride = array.shape[1]
    if stride == width:
        return array
    half = (height // 2) * (stride // 2)
    chroma = array[height:].reshape(-1)
    u = chroma[:half].reshape(height // 2, stride // 2)[:, : width // 2]
    v = chroma[half : 2 * half].reshape(height // 2, stride // 2)[:, : width // 2]
    planes = (array[:height, :width].reshape(-1), u.reshape(-1), v.reshape(-1))
    return np.concatenate(planes).reshape(height * 3 // 2, width)


class _Camera(ABC):
    """The close protocol every camera here shares; subclasses provide _capture and _close."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._closed = False

    @abstractmethod
    def _capture(self) -> Frame: ...

    @abstractmethod
    def _close(self) -> None: ...

    @property
    def closed(self) -> bool:
        return self._closed

    def capture(self) -> Frame:
        """The next frame, I420."""
        if self._closed:
            raise DriverError(f"{self.name}: camera is closed")
        return self._capture()

    def preview(self) -> Frame | None:
        """A frame for display between sensings: a live camera's next frame."""
        return self.capture()

    def close(self) -> None:
        """Release the device or file. Safe to call twice."""
        if not self._closed:
            self._closed = True
            self._close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}{' closed' if self._closed else ''}>"


class OpenCVCamera(_Camera):
    """A camera ``cv2.VideoCapture`` opens: a V4L2 index (0 is /dev/video0) or device path."""

    def __init__(self, device: int | str = 0, width: int = 320, height: int = 240) -> None:
        check_size(width, height)
        super().__init__(f"camera {device}")
        self.width, self.height = width, height
        if isinstance(device, str) and not os.path.exists(device):
            raise DriverNotFound(f"{self.name}: no such device")
        self._capture_device = cv2.VideoCapture(device)
        if not self._capture_device.isOpened():
            self._capture_device.release()
            raise DriverNotFound(f"{self.name}: cannot be opened (no such camera, or busy?)")
        self._capture_device.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        self._capture_device.set(cv2.CAP_PROP_FRAME_HEIGHT, height)

    def _capture(self) -> Frame:
        ok, bgr = self._capture_device.read()
        timestamp_s = time.monotonic()
        if not ok or bgr is None:
            raise DriverError(f"{self.name}: frame grab failed")
        return Frame(bgr_to_i420(bgr, self.width, self.height), timestamp_s)

    def _close(self) -> None:
        self._capture_device.release()


class Picamera2Camera(_Camera):
    """The Raspberry Pi camera through picamera2, asked for YUV420 (I420) frames."""

    def __init__(self, width: int = 320, height: int = 240) -> None:
        check_size(width, height)
        try:
            from picamera2 import Picamera2
        except ImportError as e:
            raise RobotctlError(
                f"Picamera2Camera needs the picamera2 package ({e}): pip install robotctl[pi]"
            ) from e
        super().__init__("picamera2")
        self.width, self.height = width, height
        try:
            self._camera = Picamera2()
        except (IndexError, RuntimeError) as e:
            raise DriverNotFound(f"{self.name}: no camera found ({e})") from e
        try:
            config = self._camera.create_video_configuration(
                main={"size": (width, height), "format": "YUV420"}
            )
            self._camera.configure(config)
            size = tuple(self._camera.camera_configuration()["main"]["size"])
            if size != (width, height):
                raise ConfigError(f"{self.name}: asked for {width}x{height}, the camera set {size}")
            self._camera.start()
        except BaseException:
            self._camera.close()
            raise

    def _capture(self) -> Frame:
        try:
            array = self._camera.capture_array("main")
        except RuntimeError as e:
            raise DriverError(f"{self.name}: capture failed ({e})") from e
        return Frame(repack_i420(array, self.width, self.height), time.monotonic())

    def _close(self) -> None:
        self._camera.stop()
        self._camera.close()


class ReplayCamera(_Camera):
    """Recorded frames, in order; at the end an error, or the first frame again with ``loop``.

    Args:
        path: a folder of frames, a raw I420 file, or a video file.
        loop: start again after the last frame instead of raising DriverError.
        size: ``(width, height)``: frames are resized to it, and raw frames are read at it
            (required for raw frames). None: images and video keep their own size.
        fps: the frame rate that timestamps count at; default the video's, else 30.
    """

    def __init__(
        self, path: str | os.PathLike[str], loop: bool = False, *,
        size: tuple[int, int] | None = None, fps: float | None = None,
    ) -> None:
        self.path = Path(path)
        super().__init__(f"replay:{self.path}")
        if size is not None:
            check_size(*size)
        if fps is not None and not fps > 0:
            raise ConfigError(f"{self.name}: fps must be positive, got {fps}")
        if not self.path.exists():
            raise DriverNotFound(f"{self.name}: no such file or folder")
        self.loop, self.size = loop, size
        self._video: cv2.VideoCapture | None = None
        self._entries: list[tuple[Path, int | None]] = []  # (file, byte offset of a raw frame)
        if self.path.is_dir() or self.path.suffix.lower() in RAW_SUFFIXES:
            self._index_files()
            self.fps = fps or 30.0
        else:
            self._video = cv2.VideoCapture(str(self.path))
            if not self._video.isOpened():
                self._video.release()
                raise DriverError(f"{self.name}: not a video OpenCV can decode")
            self.fps = fps or self._video.get(cv2.CAP_PROP_FPS) or 30.0
        self._next = 0  # entry (or video frame) to deliver next
        self.delivered = 0

    def _index_files(self) -> None:
        files = [self.path] if self.path.is_file() else sorted(
            (p for p in self.path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES + RAW_SUFFIXES
             and not p.name.startswith(".")), key=lambda p: p.name,
        )
        for file in files:
            if file.suffix.lower() in IMAGE_SUFFIXES:
                self._entries.append((file, None))
                continue
            if self.size is None:
                raise ConfigError(f"{self.name}: raw frame {file.name} needs size=(width, height)")
            frame_bytes = self.size[0] * self.size[1] * 3 // 2
            length = file.stat().st_size
            if length == 0 or length % frame_bytes:
                raise ConfigError(
                    f"{self.name}: {file.name} holds {length} bytes, not a whole number of "
                    f"{self.size[0]}x{self.size[1]} I420 frames ({frame_bytes} bytes each)"
                )
            self._entries.extend((file, offset) for offset in range(0, length, frame_bytes))
        if not self._entries:
            raise DriverNotFound(
                f"{self.name}: no frames ({', '.join(IMAGE_SUFFIXES + RAW_SUFFIXES)})"
            )

    def _load(self) -> np.ndarray | None:
        """The next frame as I420, or None after the last one."""
        if self._video is not None:
            ok, bgr = self._video.read()
            if not ok:
                return None
            return self._convert(bgr, f"video frame {self._next}")
        if self._next >= len(self._entries):
            return None
        file, offset = self._entries[self._next]
        if offset is not None:
            width, height = self.size  # type: ignore[misc]  # raw frames always have a size
            data = np.fromfile(file, np.uint8, width * height * 3 // 2, offset=offset)
            return data.reshape(height * 3 // 2, width)
        bgr = cv2.imread(str(file), cv2.IMREAD_COLOR)
        if bgr is None:
            raise DriverError(f"{self.name}: cannot read the image {file.name}")
        return self._convert(bgr, file.name)

    def _convert(self, bgr: np.ndarray, what: str) -> np.ndarray:
        height, width = bgr.shape[:2]
        if self.size is not None:
            width, height = self.size
        elif width % 2 or height % 4:
            raise DriverError(
                f"{self.name}: {what} is {width}x{height}; I420 needs an even width and a height "
                "divisible by 4: give a size to resize to"
            )
        return bgr_to_i420(bgr, width, height)

    def _rewind(self) -> None:
        self._next = 0
        if self._video is not None:
            self._video.set(cv2.CAP_PROP_POS_FRAMES, 0)

    def _capture(self) -> Frame:
        data = self._load()
        if data is None and self.loop and self.delivered:
            self._rewind()
            data = self._load()
        if data is None:
            raise DriverError(
                f"{self.name}: end of the recording after {self.delivered} frames "
                "(loop=True replays it)"
            )
        self._next += 1
        frame = Frame(data, self.delivered / self.fps)
        self.delivered += 1
        return frame

    def preview(self) -> None:
        """None: a recording has no frames between the ones it delivers to ``capture``."""
        return None

    def _close(self) -> None:
        if self._video is not None:
            self._video.release()


def open_camera(spec: str, *, width: int = 320, height: int = 240, loop: bool = False) -> Camera:
    """The camera ``spec`` names, delivering ``width`` x ``height`` frames.

    Specs: ``opencv:<index>`` or ``opencv:<device path>``, ``picamera2``, ``replay:<path>``
    (``loop`` applies to replays). The simulator's camera comes with its driver (``sim://``).
    """
    kind, _, arg = spec.partition(":")
    if kind == "opencv" and arg:
        return OpenCVCamera(int(arg) if arg.isdigit() else arg, width, height)
    if spec == "picamera2":
        return Picamera2Camera(width, height)
    if kind == "replay" and arg:
        return ReplayCamera(arg, loop, size=(width, height))
    if spec == "sim":
        raise ConfigError("camera 'sim': the simulator's camera comes with a sim:// driver")
    raise ConfigError(
        f"camera {spec!r}: expected opencv:<index or device path>, picamera2 or replay:<path>"
    )
