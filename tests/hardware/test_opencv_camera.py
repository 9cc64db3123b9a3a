"""OpenCV cameras on a tiny MJPG AVI rendered by the simulator: order, size, timestamps, tracking, failures."""

import time

import cv2
import numpy as np
import pytest

from imgep.envs.ergojr.camera import render_frame
from imgep.hardware.opencv_camera import CameraError, FrameSizeError, OpenCVCamera, VideoFileCamera
from imgep.vision.camera import Camera, CameraConfig, world_to_pixel
from imgep.vision.tracker import BallTracker

CFG = CameraConfig()
TRACKER = BallTracker()
N = 12
ANGLES = np.linspace(-np.pi, np.pi, N, endpoint=False)
BALLS_MM = np.stack([150 * np.cos(ANGLES), 150 * np.sin(ANGLES)], axis=1)  # distinct positions on the track
BALLS_PX = world_to_pixel(BALLS_MM, CFG)


def write_avi(path, frames, size=(176, 144)) -> None:
    """Write (H, W, 3) uint8 BGR frames as an MJPG AVI at 30 fps."""
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30, size)
    assert writer.isOpened()
    for frame in frames:
        writer.write(frame)
    writer.release()


@pytest.fixture
def avi(tmp_path):
    path = tmp_path / "arena.avi"
    write_avi(path, [render_frame(b, None, CFG) for b in BALLS_MM])
    return path


@pytest.fixture
def big_avi(tmp_path):
    path = tmp_path / "big.avi"
    write_avi(path, [np.full((240, 320, 3), 128, np.uint8)] * 3, size=(320, 240))
    return path


def test_file_camera_replays_in_order_and_the_ball_is_tracked(avi):
    with VideoFileCamera(avi) as cam:
        assert isinstance(cam, Camera)
        reads = [cam.read() for _ in range(N)]
        assert cam.describe()["actual"]["width"] == 176
    times = [t for t, _ in reads]
    assert bool(np.all(np.diff(times) > 0))
    for (_, frame), expected in zip(reads, BALLS_PX, strict=True):
        assert frame.shape == (144, 176, 3) and frame.dtype == np.uint8
        found = TRACKER.find_ball(frame)
        assert found.detected and np.hypot(*(found.centre_px - expected)) < 3  # MJPG is lossy


def test_file_camera_end_of_file_and_loop(avi):
    with VideoFileCamera(avi) as cam:
        for _ in range(N):
            cam.read()
        with pytest.raises(CameraError, match=f"{avi}.*end of file after {N} frames"):
            cam.read()
    with VideoFileCamera(avi, loop=True) as cam:
        frames = [cam.read()[1] for _ in range(N + 2)]
    assert np.array_equal(frames[0], frames[N]) and np.array_equal(frames[1], frames[N + 1])


def test_file_camera_read_latency(avi):
    with VideoFileCamera(avi, loop=True) as cam:
        start = time.perf_counter()
        for _ in range(50):
            cam.read()
        per_read = (time.perf_counter() - start) / 50
    assert per_read < 0.02


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(CameraError, match="nope.avi: no such file"):
        VideoFileCamera(tmp_path / "nope.avi")
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"not a video" * 100)
    with pytest.raises(CameraError, match="junk.avi: OpenCV cannot open it"):
        VideoFileCamera(junk)
    with pytest.raises(CameraError, match="junk.avi.*OpenCV cannot open it"):
        OpenCVCamera(str(junk))


def test_wrong_size_video_is_refused_naming_both_sizes(big_avi):
    with VideoFileCamera(big_avi) as cam, pytest.raises(FrameSizeError, match=r"big.avi.*320×240.*176×144"):
        cam.read()
    with pytest.raises(FrameSizeError, match=r"big.avi.*320×240.*176×144"):
        OpenCVCamera(str(big_avi))


def test_opencv_camera_on_a_file_through_the_grabber_thread(avi):
    with OpenCVCamera(str(avi), warmup=1, reopen_tries=3, reopen_delay_s=0.01) as cam:
        assert isinstance(cam, Camera)
        reads = [cam.read() for _ in range(8)]
        info = cam.describe()
    assert info["actual"]["width"] == 176 and info["actual"]["height"] == 144 and info["actual"]["backend"]
    assert info["requested"] == {"width": 176, "height": 144, "fps": 30.0}
    times = [t for t, _ in reads]
    assert bool(np.all(np.diff(times) > 0))  # every read is a fresh frame
    for _, frame in reads:
        assert frame.shape == (144, 176, 3)
        found = TRACKER.find_ball(frame)
        assert found.detected and np.min(np.hypot(*(BALLS_PX - found.centre_px).T)) < 3


class DyingCapture:
    """A fake cv2.VideoCapture that delivers ``frames`` frames, then nothing; reopening it fails."""

    def __init__(self, frames: int, opened: bool = True) -> None:
        self.left, self.opened = frames, opened
        self.frame = render_frame(BALLS_MM[0], None, CFG)

    def isOpened(self):  # noqa: N802 - OpenCV's name
        return self.opened

    def set(self, prop, value):
        return True

    def get(self, prop):
        return 30.0

    def getBackendName(self):  # noqa: N802
        return "FAKE"

    def read(self):
        return (True, self.frame.copy()) if self.grab() else (False, None)

    def grab(self):
        self.left -= 1
        time.sleep(0.002)
        return self.left >= 0

    def retrieve(self):
        return True, self.frame.copy()

    def release(self):
        pass


def test_device_that_stops_delivering_is_reopened_then_fails():
    opened = []

    def opener(source):
        opened.append(source)
        return DyingCapture(20 if len(opened) == 1 else 0, opened=len(opened) == 1)

    cam = OpenCVCamera(7, warmup=2, reopen_tries=3, reopen_delay_s=0.01, read_timeout_s=1.0, opener=opener)
    try:
        with pytest.raises(CameraError, match="camera 7: stopped delivering frames; 3 reopen tries failed"):
            for _ in range(100):
                cam.read()
        assert len(opened) == 4  # the first open and 3 tries
        assert cam.describe()["actual"]["backend"] == "FAKE"
    finally:
        cam.close()


def test_read_times_out_without_a_fresh_frame():
    cam = OpenCVCamera(0, warmup=1, reopen_tries=1000, reopen_delay_s=0.05, read_timeout_s=0.1,
                       opener=lambda s: DyingCapture(1))  # fmt: skip
    try:
        with pytest.raises(CameraError, match="camera 0: no new frame within 0.1 s"):
            cam.read()
    finally:
        cam.close()
