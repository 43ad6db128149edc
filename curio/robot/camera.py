"""The webcam grabber: a thread that always holds the newest frame, resized for the agent.

A USB webcam on a Raspberry Pi delivers 30 frames a second at best, and `cv2.VideoCapture.read`
blocks until the next one, so the 30 ms loop never calls it. A grabber thread reads frames as
they come, resizes each to the agent's input (`cv2.resize`, INTER_AREA), converts BGR to RGB
(or to grey for one channel) and keeps only the newest, stamped with `time.monotonic()` when
`read` returned. `latest()` hands that frame over without waiting; the loop logs its age.

Note: the timestamp is when the frame reached the grabber, not its exposure: the driver's
buffer adds up to one frame period (the grabber asks V4L2 for a buffer of one frame, which not
every driver honours), so the true age is at least the logged one.
"""

from __future__ import annotations

import contextlib
import threading
import time

import numpy as np

from curio.robot.types import Frame

__all__ = ["Camera", "convert"]


def convert(image: np.ndarray, size, channels: int, *, bgr: bool = True) -> np.ndarray:
    """A colour (BGR as OpenCV gives it, or RGB with `bgr=False`) or grey frame -> uint8
    [H, W, channels] of `size` (H, W): resized with INTER_AREA, then RGB or grey (Rec. 601)."""
    import cv2

    h, w = size
    if image.shape[:2] != (h, w):
        image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
    if image.ndim == 2:
        image = image[:, :, None]
    if channels == 1:
        if image.shape[2] == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY if bgr else cv2.COLOR_RGB2GRAY)
            image = image[:, :, None]
    elif image.shape[2] == 1:
        image = np.repeat(image, 3, axis=2)
    elif bgr:
        image = cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(image, dtype=np.uint8)


class Camera:
    """OpenCV capture on a grabber thread that keeps the newest frame.

    Example (a video file stands in for a webcam; the file is read at its own frame rate):
      >>> import tempfile, cv2, numpy as np
      >>> path = tempfile.mkdtemp() + "/v.avi"
      >>> out = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"MJPG"), 30, (64, 48))
      >>> for _ in range(3):
      ...     _ = out.write(np.zeros((48, 64, 3), np.uint8))
      >>> out.release()
      >>> cam = Camera(path, size=(12, 16)).start()
      >>> cam.size, cam.latest().image.shape
      ((48, 64), (12, 16, 3))
      >>> cam.close()

    Args:
      source: a V4L2 device index (opened with `cv2.CAP_V4L2`), or a path or URL that OpenCV
        opens itself (a video file, `/dev/video0`, an RTSP stream).
      size: (H, W) of the frames handed to the agent (120 × 160 for seed A's).
      channels: 3 for RGB, 1 for grey ([H, W, 1]).
      capture_size: (H, W) asked of the device, before resizing; default `size`. The device may
        give another: `.size` is what it gave.
      fps: frame rate asked of the device, and the rate a video file is read at (a file would
        otherwise be read as fast as it decodes); default 30, or the file's own rate.
      loop_file: start a video file again at its end (otherwise the grabber stops there and
        `latest()` keeps the last frame).
      reopen_after_s: a live camera whose reads have failed for this long is released and
        opened again (a webcam that died or was unplugged and put back), with backoff; the
        loop holds the wheels meanwhile, as the newest frame ages. `reopens` counts them.
    """

    def __init__(
        self,
        source: int | str,
        size: tuple[int, int] = (120, 160),
        channels: int = 3,
        *,
        capture_size: tuple[int, int] | None = None,
        fps: float | None = None,
        loop_file: bool = False,
        reopen_after_s: float = 0.5,
    ):
        if channels not in (1, 3):
            raise ValueError(f"channels must be 1 (grey) or 3 (RGB), got {channels!r}")
        for name, value in (("size", size), ("capture_size", capture_size or size)):
            if len(value) != 2 or not all(isinstance(v, int) and v > 0 for v in value):
                raise ValueError(f"{name} must be (height, width) in pixels, got {value!r}")
        if fps is not None and not fps > 0:
            raise ValueError(f"fps must be positive, got {fps!r}")
        if isinstance(source, str) and source.isdigit():
            source = int(source)
        self.source = source
        self.out_size = tuple(size)
        self.channels = channels
        self.capture_size = tuple(capture_size or size)
        self.fps = fps
        self.loop_file = loop_file
        self.size: tuple[int, int] | None = None  # what the device gave, read back by start()
        self.frames = 0  # frames grabbed
        self.errors = 0  # failed reads
        self.reopens = 0  # times a dead live camera was opened again
        if not reopen_after_s > 0:
            raise ValueError(f"reopen_after_s must be positive, got {reopen_after_s!r}")
        self.reopen_after_s = float(reopen_after_s)
        self._latest: Frame | None = None
        self._cap = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._period = 0.0  # pacing of a video file; 0 for a live device

    @property
    def is_file(self) -> bool:
        return isinstance(self.source, str) and not self.source.startswith("/dev/")

    def _describe(self) -> str:
        h, w = self.capture_size
        if isinstance(self.source, int):
            return (
                f"cv2.VideoCapture({self.source}, cv2.CAP_V4L2) asking for MJPG {w}×{h} "
                f"(is /dev/video{self.source} there, readable by this user (group video), "
                "and not held by another program?)"
            )
        return f"cv2.VideoCapture({self.source!r}) (does the file or device exist?)"

    def start(self) -> Camera:
        """Open the device, read the first frame (to learn its size), start the grabber thread.

        Returns:
          self, so that `Camera(0).start()` reads well.

        Raises:
          RuntimeError: the camera cannot be opened or gives no first frame; the message names
            the source and what was tried.
        """

        if self._thread is not None:
            return self
        cap = self._open()
        ok, image = cap.read()
        if not ok or image is None:
            cap.release()
            raise RuntimeError(
                f"camera {self.source!r} opened but gave no frame: {self._describe()}"
            )
        self.size = (int(image.shape[0]), int(image.shape[1]))
        self._cap = cap
        self._store(image, time.monotonic())
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="curio-camera", daemon=True)
        self._thread.start()
        return self

    def _open(self):
        """Open the capture and ask for the format, size, rate and buffer (RuntimeError if it
        cannot be opened)."""
        import cv2

        if isinstance(self.source, int):
            cap = cv2.VideoCapture(self.source, cv2.CAP_V4L2)
        else:
            cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            cap.release()
            raise RuntimeError(f"cannot open camera {self.source!r}: tried {self._describe()}")
        if not self.is_file:
            h, w = self.capture_size
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"MJPG"))
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, w)
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, h)
            cap.set(cv2.CAP_PROP_FPS, self.fps or 30.0)
            cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        else:
            file_fps = cap.get(cv2.CAP_PROP_FPS)
            self._period = 1.0 / (self.fps or (file_fps if file_fps > 0 else 30.0))
        return cap

    def latest(self) -> Frame | None:
        """The newest frame, or None before the first; never blocks."""
        return self._latest

    def close(self) -> None:
        """Stop the grabber thread and release the device; safe to call twice."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __enter__(self) -> Camera:
        return self.start()

    def __exit__(self, *exc_info) -> None:
        self.close()

    def convert(self, image: np.ndarray) -> np.ndarray:
        """A BGR frame as OpenCV gives it -> uint8 [H, W, channels] of `size`, RGB or grey."""
        return convert(image, self.out_size, self.channels)

    def _store(self, image: np.ndarray, t: float) -> None:
        frame = Frame(image=self.convert(image), t=t, seq=self.frames)
        self.frames += 1
        self._latest = frame  # one reference assignment: readers see the old or the new frame

    def _run(self) -> None:
        import cv2

        cap = self._cap
        next_t = time.monotonic() + self._period
        failures = 0
        last_ok = time.monotonic()
        while not self._stop.is_set():
            if self._period:
                # a file stands in for a live camera: hand its frames over at the frame rate
                delay = next_t - time.monotonic()
                if delay > 0:
                    self._stop.wait(delay)
                next_t = max(next_t + self._period, time.monotonic())
            ok, image = cap.read()
            t = time.monotonic()
            if ok and image is not None:
                failures = 0
                last_ok = t
                self._store(image, t)
                continue
            self.errors += 1
            if self.is_file:
                if not self.loop_file:
                    return
                cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
                continue
            failures += 1
            # a live camera that stops giving frames: the loop sees the frames' age grow and
            # holds the wheels; after reopen_after_s, release it and open it again
            if t - last_ok >= self.reopen_after_s:
                cap = self._reopen(cap)
                last_ok = time.monotonic()
                continue
            self._stop.wait(min(0.5, 0.01 * failures))

    def _reopen(self, cap):
        """Release a dead capture and open the source again until it opens (or close)."""
        delay = 0.05
        with contextlib.suppress(Exception):
            cap.release()
        while not self._stop.is_set():
            try:
                cap = self._open()
            except RuntimeError:
                self._stop.wait(delay)
                delay = min(2 * delay, 1.0)
                continue
            self._cap = cap
            self.reopens += 1
            return cap
        return cap
