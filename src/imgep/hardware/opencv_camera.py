"""Real cameras behind the :class:`~imgep.vision.camera.Camera` protocol: a live OpenCV device and a video file.

:class:`OpenCVCamera` opens ``cv2.VideoCapture`` by device index, path or URL, asks for a one-frame driver buffer
and runs a grabber thread that keeps only the newest frame with its capture time: V4L2 otherwise queues stale
frames and a slow reader would see the past (spec robot.md pitfall 5). ``read()`` waits for a frame newer than the
last one it returned. When the device stops delivering, the grabber reopens it a bounded number of times (APEX:
600 × 0.1 s) and then reports a :class:`CameraError` to the next ``read()``.

:class:`VideoFileCamera` replays a video file frame by frame in order, in the caller's thread (deterministic), for
tests and replays.

Both refuse frames of another size than the configured one (176×144 by default) instead of resizing them: the
pipeline's crop and the tracker's thresholds on radii assume the calibrated size.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from imgep.errors import ImgepError

__all__ = ["CameraError", "FrameSizeError", "OpenCVCamera", "VideoFileCamera"]

Opener = Callable[[int | str], cv2.VideoCapture]


class CameraError(ImgepError):
    """A camera that cannot be opened, stops delivering, or delivers frames of the wrong size."""


class FrameSizeError(CameraError):
    """A camera whose frames are not the configured (height, width, 3) uint8; reopening does not help."""


def _open_capture(source: int | str) -> cv2.VideoCapture:
    return cv2.VideoCapture(source)


def _check_frame(frame: np.ndarray, width: int, height: int, name: str) -> None:
    """Raise a CameraError unless ``frame`` is (height, width, 3) uint8."""
    if frame.shape != (height, width, 3) or frame.dtype != np.uint8:
        got = f"{frame.shape[1]}×{frame.shape[0]}" if frame.ndim >= 2 else str(frame.shape)
        channels = frame.shape[2] if frame.ndim == 3 else 1
        raise FrameSizeError(f"camera {name}: delivers {got} frames with {channels} channel(s) {frame.dtype}, "
                          f"expected {width}×{height} BGR uint8")  # fmt: skip


class OpenCVCamera:
    """A live camera (device index, file path or stream URL) read by a grabber thread that keeps the newest frame.

    ``read() -> (t_ns, frame)``: ``t_ns`` is ``clock()`` just after the frame was grabbed, ``frame`` (height,
    width, 3) uint8 BGR. ``actual`` holds the resolution, fps and backend the device really gave.
    """

    def __init__(
        self,
        source: int | str,
        *,
        width: int = 176,
        height: int = 144,
        fps: float = 30,
        warmup: int = 5,
        reopen_tries: int = 600,
        reopen_delay_s: float = 0.1,
        read_timeout_s: float = 2.0,
        clock: Callable[[], int] = time.monotonic_ns,
        opener: Opener = _open_capture,
    ) -> None:
        self.source, self.width, self.height, self.fps = source, width, height, fps
        self.warmup, self.reopen_tries, self.reopen_delay_s = warmup, reopen_tries, reopen_delay_s
        self.read_timeout_s, self.clock, self._opener = read_timeout_s, clock, opener
        self.name = repr(source)
        self.actual: dict = {}
        self.frames_grabbed = self.reopens = 0
        self._cond = threading.Condition()
        self._frame: np.ndarray | None = None
        self._t_ns, self._seq, self._returned_seq = 0, 0, 0
        self._error: CameraError | None = None
        self._stop = threading.Event()
        self._cap = self._open()
        self._thread = threading.Thread(target=self._grab_loop, name=f"camera {self.name}", daemon=True)
        self._thread.start()

    # -- opening -------------------------------------------------------------------------------------------------
    def _open(self) -> cv2.VideoCapture:
        """Open the source, request size, fps and a 1-frame buffer, record the actual values, discard warm-up."""
        cap = self._opener(self.source)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"camera {self.name}: OpenCV cannot open it")
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.width)
        cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.height)
        cap.set(cv2.CAP_PROP_FPS, self.fps)
        frame = None
        for _ in range(max(1, self.warmup)):  # discard the warm-up frames, keep the last good one for its size
            ok, grabbed = cap.read()
            if not ok or grabbed is None:
                break
            frame = grabbed
        if frame is None:
            cap.release()
            raise CameraError(f"camera {self.name}: opened but delivers no frame")
        try:
            _check_frame(frame, self.width, self.height, self.name)
        except CameraError:
            cap.release()
            raise
        self.actual = {
            "width": int(frame.shape[1]),
            "height": int(frame.shape[0]),
            "fps": float(cap.get(cv2.CAP_PROP_FPS)),
            "backend": _backend_name(cap),
        }
        return cap

    def _reopen(self) -> cv2.VideoCapture | None:
        """Up to ``reopen_tries`` attempts ``reopen_delay_s`` apart; None when all fail or the camera is closing."""
        self._cap.release()
        for _ in range(self.reopen_tries):
            if self._stop.wait(self.reopen_delay_s):
                return None
            try:
                cap = self._open()
            except FrameSizeError:
                raise
            except CameraError:
                continue
            self.reopens += 1
            return cap
        return None

    # -- the grabber thread --------------------------------------------------------------------------------------
    def _grab_loop(self) -> None:
        try:
            while not self._stop.is_set():
                if not self._cap.grab():
                    cap = self._reopen()
                    if cap is None:
                        if not self._stop.is_set():
                            self._fail(CameraError(f"camera {self.name}: stopped delivering frames; "
                                                   f"{self.reopen_tries} reopen tries failed"))  # fmt: skip
                        return
                    self._cap = cap
                    continue
                t_ns = self.clock()
                ok, frame = self._cap.retrieve()
                if not ok or frame is None:
                    continue
                _check_frame(frame, self.width, self.height, self.name)
                with self._cond:
                    self._frame, self._t_ns = frame, t_ns
                    self._seq += 1
                    self.frames_grabbed += 1
                    self._cond.notify_all()
        except CameraError as e:
            self._fail(e)
        except Exception as e:  # noqa: BLE001 - a dead grabber must surface in read(), not vanish
            self._fail(CameraError(f"camera {self.name}: grabber failed: {type(e).__name__}: {e}"))

    def _fail(self, error: CameraError) -> None:
        with self._cond:
            self._error = error
            self._cond.notify_all()

    # -- the Camera protocol -------------------------------------------------------------------------------------
    def read(self) -> tuple[int, np.ndarray]:
        """The newest frame grabbed after the previous read: (t_ns, (H, W, 3) uint8 BGR), waiting for a fresh one.

        Raises CameraError when no fresh frame comes within ``read_timeout_s``, or when the device failed.
        """
        with self._cond:
            self._cond.wait_for(lambda: self._seq > self._returned_seq or self._error is not None, self.read_timeout_s)
            if self._seq > self._returned_seq:
                self._returned_seq = self._seq
                return self._t_ns, self._frame
            if self._error is not None:
                raise self._error
            if self._stop.is_set():
                raise CameraError(f"camera {self.name}: read after close")
            raise CameraError(f"camera {self.name}: no new frame within {self.read_timeout_s:g} s")

    def describe(self) -> dict:
        """The camera for a run manifest: source, requested and actual resolution and fps, backend, counters."""
        return {
            "kind": "opencv",
            "source": self.source if isinstance(self.source, int) else str(self.source),
            "requested": {"width": self.width, "height": self.height, "fps": float(self.fps)},
            "actual": dict(self.actual),
            "buffersize": 1,
            "warmup_frames": self.warmup,
            "frames_grabbed": self.frames_grabbed,
            "reopens": self.reopens,
        }

    def close(self) -> None:
        """Stop the grabber and release the device; idempotent."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=max(2.0, 2 * self.reopen_delay_s))
        self._cap.release()
        with self._cond:
            self._cond.notify_all()

    def __enter__(self) -> OpenCVCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _backend_name(cap: cv2.VideoCapture) -> str:
    try:
        return str(cap.getBackendName())
    except cv2.error:
        return "unknown"


class VideoFileCamera:
    """Replays a video file frame by frame, in order, in the caller's thread (deterministic).

    ``read() -> (clock() ns, (height, width, 3) uint8 BGR)``; at the end of the file a CameraError, or back to the
    first frame when ``loop``. ``index`` is the number of the next frame in the file (0-based).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        loop: bool = False,
        width: int = 176,
        height: int = 144,
        clock: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.path, self.loop, self.width, self.height, self.clock = Path(path), loop, width, height, clock
        self.index = self.frames_read = 0
        if not self.path.is_file():
            raise CameraError(f"video file {self.path}: no such file")
        self._cap = cv2.VideoCapture(str(self.path))
        if not self._cap.isOpened():
            self._cap.release()
            raise CameraError(f"video file {self.path}: OpenCV cannot open it as a video")
        self.actual = {
            "width": int(self._cap.get(cv2.CAP_PROP_FRAME_WIDTH)),
            "height": int(self._cap.get(cv2.CAP_PROP_FRAME_HEIGHT)),
            "fps": float(self._cap.get(cv2.CAP_PROP_FPS)),
            "frames": int(self._cap.get(cv2.CAP_PROP_FRAME_COUNT)),
            "backend": _backend_name(self._cap),
        }

    def read(self) -> tuple[int, np.ndarray]:
        """The next frame of the file: (t_ns, (H, W, 3) uint8 BGR)."""
        ok, frame = self._cap.read()
        if not ok and self.loop and self.index > 0:
            self._cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            self.index = 0
            ok, frame = self._cap.read()
        if not ok or frame is None:
            what = "end of file" if self.index else "no decodable frame"
            raise CameraError(f"video file {self.path}: {what} after {self.index} frames")
        t_ns = self.clock()
        _check_frame(frame, self.width, self.height, str(self.path))
        self.index += 1
        self.frames_read += 1
        return t_ns, frame

    def describe(self) -> dict:
        """The replay source for a run manifest."""
        return {"kind": "video_file", "source": str(self.path), "loop": self.loop,
                "requested": {"width": self.width, "height": self.height}, "actual": dict(self.actual)}  # fmt: skip

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> VideoFileCamera:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
