"""Frame sources: camera index, video file, folder of frames, in-memory iterator.

Every source yields :class:`Frame` objects; a frame that could not be read has
``image = None`` (the tracker reports ``status="no_frame"``) instead of raising.  Opening a
missing camera or a bad path raises :class:`pamtune.errors.ConfigError` with a clear message.
"""
from __future__ import annotations

import contextlib
import logging
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

import cv2
import numpy as np

from ...errors import ConfigError, DataError

log = logging.getLogger(__name__)

IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
_SOURCE_ALLOWED = "a camera index (0, 1, ...), a video file, or a folder of PNG/JPG frames"


@dataclass
class Frame:
    """One frame from a source.

    Attributes
    ----------
    image : numpy.ndarray or None
        BGR uint8 image, or ``None`` when the source failed to deliver this frame.
    index : int
        Frame number from the source (0-based).
    t_wall : float
        ``time.time()`` when the frame was captured/read (s).
    t_mono : float
        ``time.monotonic()`` at the same moment (s).
    t_source : float
        Time on the source's clock (s): video position for files, ``index / fps`` for folders
        and iterators, monotonic time for cameras.
    name : str
        File name for folders, empty otherwise.
    """

    image: np.ndarray | None
    index: int
    t_wall: float
    t_mono: float
    t_source: float
    name: str = ""


@contextlib.contextmanager
def _quiet_opencv() -> Iterator[None]:
    """Silence OpenCV's own warnings (e.g. V4L2 'can't open camera by index') temporarily."""
    try:
        old = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
    except Exception:  # pragma: no cover - very old builds
        old = None
    try:
        yield
    finally:
        if old is not None:
            cv2.utils.logging.setLogLevel(old)


class FrameSource:
    """Base class: an iterable of :class:`Frame`, usable as a context manager."""

    description = "source"
    fps: float = 30.0

    def __iter__(self) -> Iterator[Frame]:
        raise NotImplementedError

    def close(self) -> None:
        """Release the device/file."""

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class CameraSource(FrameSource):
    """A camera by index (``cv2.VideoCapture(index)``).

    Parameters
    ----------
    index : int
        Camera index.
    width, height : int
        Requested resolution (default 1280x720).
    fps : float
        Requested frame rate.
    max_failures : int
        Consecutive failed reads after which the camera counts as gone (iteration stops).

    Raises
    ------
    pamtune.errors.ConfigError
        If the camera cannot be opened.
    """

    def __init__(self, index: int, width: int = 1280, height: int = 720, fps: float = 30.0,
                 max_failures: int = 30) -> None:
        self.index = int(index)
        self.description = f"camera {self.index}"
        with _quiet_opencv():
            cap = cv2.VideoCapture(self.index)
            opened = cap.isOpened()
        if not opened:
            cap.release()
            raise ConfigError("--source", self.index,
                              f"an available camera index: camera {self.index} could not be opened "
                              f"(no such device, busy, or no permission)")
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        cap.set(cv2.CAP_PROP_FPS, fps)
        self.cap = cap
        self.fps = float(cap.get(cv2.CAP_PROP_FPS) or fps)
        self.max_failures = int(max_failures)

    def __iter__(self) -> Iterator[Frame]:
        i = fails = 0
        while self.cap is not None:
            ok, img = self.cap.read()
            tw, tm = time.time(), time.monotonic()
            if not ok:
                fails += 1
                if fails >= self.max_failures:
                    log.warning("%s: %d consecutive failed reads, stopping", self.description, fails)
                    return
                yield Frame(None, i, tw, tm, tm)
            else:
                fails = 0
                yield Frame(img, i, tw, tm, tm)
            i += 1

    def close(self) -> None:
        if getattr(self, "cap", None) is not None:
            self.cap.release()
            self.cap = None


class VideoFileSource(FrameSource):
    """A video file (any container/codec the installed OpenCV reads; MJPG .avi, mp4v .mp4).

    Raises
    ------
    pamtune.errors.ConfigError
        If the file does not exist or cannot be decoded as video.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.description = f"video {self.path}"
        if not self.path.is_file():
            raise ConfigError("--source", str(path), _SOURCE_ALLOWED + " (file not found)")
        with _quiet_opencv():
            cap = cv2.VideoCapture(str(self.path))
            opened = cap.isOpened()
        if not opened:
            cap.release()
            raise ConfigError("--source", str(path), _SOURCE_ALLOWED + " (OpenCV cannot open this file as video)")
        self.cap = cap
        fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = float(fps) if fps and fps > 0 else 30.0

    def __iter__(self) -> Iterator[Frame]:
        i = 0
        while self.cap is not None:
            ok, img = self.cap.read()
            if not ok:
                return
            tw, tm = time.time(), time.monotonic()
            pos = self.cap.get(cv2.CAP_PROP_POS_MSEC)
            t_src = pos / 1e3 if pos and pos > 0 else i / self.fps
            yield Frame(img, i, tw, tm, t_src)
            i += 1

    def close(self) -> None:
        if getattr(self, "cap", None) is not None:
            self.cap.release()
            self.cap = None


class FolderSource(FrameSource):
    """A folder of image files, read in sorted name order.

    Parameters
    ----------
    folder : str or Path
        Directory with PNG/JPG/BMP/TIFF frames.
    fps : float
        Nominal frame rate (sets ``t_source = index / fps``).

    Raises
    ------
    pamtune.errors.ConfigError
        If the folder does not exist.
    pamtune.errors.DataError
        If it holds no image files.
    """

    def __init__(self, folder: str | Path, fps: float = 30.0) -> None:
        self.folder = Path(folder)
        self.description = f"folder {self.folder}"
        if not self.folder.is_dir():
            raise ConfigError("--source", str(folder), _SOURCE_ALLOWED + " (folder not found)")
        self.files = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_EXTS and p.is_file())
        if not self.files:
            raise DataError(f"{self.folder}: no image files ({', '.join(IMAGE_EXTS)}) in the folder")
        self.fps = float(fps)

    def __iter__(self) -> Iterator[Frame]:
        for i, p in enumerate(self.files):
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            tw, tm = time.time(), time.monotonic()
            if img is None:
                log.warning("%s: cannot decode %s", self.description, p.name)
            yield Frame(img, i, tw, tm, i / self.fps, p.name)


class IterableSource(FrameSource):
    """Frames from memory: an iterable of BGR arrays (``None`` items = missing frames)."""

    def __init__(self, frames: Iterable[np.ndarray | None], fps: float = 30.0) -> None:
        self.frames = frames
        self.fps = float(fps)
        self.description = "in-memory frames"

    def __iter__(self) -> Iterator[Frame]:
        for i, img in enumerate(self.frames):
            yield Frame(img, i, time.time(), time.monotonic(), i / self.fps)


def open_source(spec: Any, width: int = 1280, height: int = 720, fps: float = 30.0) -> FrameSource:
    """Open a frame source from a CLI-style spec.

    Parameters
    ----------
    spec : int, str, Path or iterable
        ``0`` / ``"0"``: camera index; a path to a video file; a path to a folder of frames;
        or any iterable of BGR arrays.
    width, height, fps : int, int, float
        Requested camera mode (cameras only; ``fps`` is the nominal rate of folders/iterators).

    Returns
    -------
    FrameSource

    Raises
    ------
    pamtune.errors.ConfigError
        Unknown/missing path, camera that cannot be opened.
    pamtune.errors.DataError
        Empty folder.
    """
    if isinstance(spec, FrameSource):
        return spec
    if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
        return CameraSource(int(spec), width, height, fps)
    if isinstance(spec, (str, os.PathLike)):
        s = os.fspath(spec)
        if s.strip().isdigit():
            return CameraSource(int(s), width, height, fps)
        p = Path(s).expanduser()
        if p.is_dir():
            return FolderSource(p, fps)
        if p.is_file():
            return VideoFileSource(p)
        raise ConfigError("--source", s, _SOURCE_ALLOWED + " (no such file or folder)")
    if isinstance(spec, np.ndarray):
        return IterableSource([spec], fps)
    if hasattr(spec, "__iter__"):
        return IterableSource(spec, fps)
    raise ConfigError("source", repr(spec), _SOURCE_ALLOWED + ", or an iterable of frames")
