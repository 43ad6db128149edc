"""The camera grabber, on MJPG video files written here (no webcam needed)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from curio.robot.camera import Camera

cv2 = pytest.importorskip("cv2")


def _video(path, frames: int, size=(240, 320), fps=30.0) -> str:
    """Left half red, right half blue (BGR on disk); frame i's top-left block has grey 8·i."""
    h, w = size
    out = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (w, h))
    assert out.isOpened()
    for i in range(frames):
        image = np.zeros((h, w, 3), np.uint8)
        image[:, : w // 2] = (0, 0, 255)
        image[:, w // 2 :] = (255, 0, 0)
        image[: h // 4, : w // 4] = 8 * i
        out.write(image)
    out.release()
    return str(path)


def test_frames_are_resized_and_rgb_and_size_is_read_back(tmp_path):
    with Camera(_video(tmp_path / "v.avi", 5), size=(120, 160)) as cam:
        assert cam.size == (240, 320)
        frame = cam.latest()
    assert frame.image.shape == (120, 160, 3) and frame.image.dtype == np.uint8
    left, right = frame.image[80, 20].astype(int), frame.image[80, 140].astype(int)
    assert left[0] > 200 and left[2] < 50  # red in RGB order
    assert right[2] > 200 and right[0] < 50  # blue


def test_grey_frames_have_one_channel(tmp_path):
    with Camera(_video(tmp_path / "v.avi", 3, size=(48, 64)), size=(24, 32), channels=1) as cam:
        image = cam.latest().image
    assert image.shape == (24, 32, 1)
    # the luminance of pure red (0.299 · 255) and of pure blue (0.114 · 255)
    assert abs(int(image[20, 2, 0]) - 76) < 12 and abs(int(image[20, 30, 0]) - 29) < 12


def test_latest_is_always_the_newest_frame_and_its_age_is_known(tmp_path):
    path = _video(tmp_path / "v.avi", 30, size=(48, 64))
    with Camera(path, size=(48, 64), fps=200.0) as cam:
        seen = []
        deadline = time.monotonic() + 20
        while cam.frames < 30 and time.monotonic() < deadline:
            frame = cam.latest()
            assert frame is not None
            seen.append((frame.seq, frame.t, int(frame.image[2, 2, 0])))
            assert 0 <= time.monotonic() - frame.t  # an age, never from the future
            time.sleep(0.002)
        final = cam.latest()
    seqs = [s for s, _, _ in seen]
    assert seqs == sorted(seqs)  # never an older frame after a newer one
    ts = [t for _, t, _ in seen]
    assert ts == sorted(ts)
    # the last frame of the file is the one held at the end: grey 8 · 29 in its corner
    assert final.seq == 29 and abs(int(final.image[2, 2, 0]) - 8 * 29) < 12
    # each frame's content is the frame the file has at that position (seq i has grey 8 · i)
    for seq, _, grey in seen:
        assert abs(grey - 8 * seq) < 12


def test_latest_never_waits_for_a_frame(tmp_path):
    # a file read at 2 frames a second: latest() returns at once with the frame it holds
    with Camera(_video(tmp_path / "v.avi", 10, size=(48, 64)), size=(48, 64), fps=2.0) as cam:
        first = cam.latest()
        calls = [cam.latest() for _ in range(1000)]
    assert all(f is first or f.seq > first.seq for f in calls)
    assert calls[-1].seq <= 2  # well under a second passed: the grabber did not run ahead


def test_a_file_can_loop_and_close_is_idempotent(tmp_path):
    cam = Camera(
        _video(tmp_path / "v.avi", 3, size=(48, 64)), size=(48, 64), fps=300, loop_file=True
    )
    cam.start()
    deadline = time.monotonic() + 20
    while cam.frames < 10 and time.monotonic() < deadline:
        time.sleep(0.01)
    cam.close()
    cam.close()
    assert cam.frames >= 10  # more frames than the file has


def test_cannot_open_names_the_source_and_what_was_tried(tmp_path):
    with pytest.raises(RuntimeError, match=r"cannot open camera .*missing\.avi"):
        Camera(str(tmp_path / "missing.avi")).start()
    with pytest.raises(RuntimeError, match=r"camera 97.*CAP_V4L2.*MJPG 160×120.*/dev/video97"):
        Camera(97).start()
    with pytest.raises(RuntimeError, match=r"cannot open camera 96"):
        Camera("96").start()  # a digit string is a device index, as on the command line


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"channels": 2}, "channels"),
        ({"size": (0, 10)}, "size"),
        ({"capture_size": (10,)}, "capture_size"),
        ({"fps": 0}, "fps"),
    ],
)
def test_bad_arguments_are_clear_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Camera(0, **kwargs)


class _DyingCapture:
    """A stand-in for cv2.VideoCapture: the first one opened dies after 5 frames (a webcam
    unplugged); the next opens once the 'device' is back and gives frames."""

    opened = 0
    back = False

    def __init__(self, *args):
        type(self).opened += 1
        self.number = type(self).opened
        self.reads = 0

    def isOpened(self):
        return self.number == 1 or type(self).back

    def set(self, *args):
        return True

    def get(self, *args):
        return 0.0

    def read(self):
        self.reads += 1
        time.sleep(0.005)
        if self.number == 1 and self.reads > 5:
            return False, None
        return True, np.full((48, 64, 3), self.number, np.uint8)

    def release(self):
        pass


def test_a_dead_live_camera_is_opened_again_when_it_comes_back(monkeypatch):
    import cv2

    monkeypatch.setattr(cv2, "VideoCapture", _DyingCapture)
    cam = Camera(0, size=(12, 16), reopen_after_s=0.1).start()
    try:
        end = time.monotonic() + 5.0
        while cam.errors == 0 and time.monotonic() < end:
            time.sleep(0.01)
        stale = cam.latest()
        time.sleep(0.3)  # dead, and the device not back yet: reopening fails, frames age
        assert cam.reopens == 0 and cam.latest() is stale and _DyingCapture.opened > 2
        _DyingCapture.back = True
        while cam.reopens == 0 and time.monotonic() < end:
            time.sleep(0.01)
        while cam.latest().seq == stale.seq and time.monotonic() < end:
            time.sleep(0.01)
        assert cam.reopens == 1 and cam.latest().seq > stale.seq
        assert cam.latest().image[0, 0, 0] > 1  # from the capture opened again
    finally:
        cam.close()
