"""Episode videos: frames composed from sensors, a person's view and text, written as H.264 MP4.

Browsers play H.264 in an MP4 with ``yuv420p`` pixels; OpenCV's ``mp4v`` (MPEG-4 part 2) they do not.
:class:`Mp4Writer` pipes frames to the ffmpeg that imageio-ffmpeg ships in its wheel (libx264,
``+faststart`` so a browser starts playing before the file is loaded), into a temporary file that is
renamed over the target when the episode ends: a killed run leaves no half video.

A frame is panels side by side at one height (:func:`panel`: a sensor's CHW or a render's HWC uint8
image, grey, RGB or a stack of RGB frames, of which the newest is shown; a float vector as text) over a black strip of
text lines (the action, the reward, the world's declared metrics).
"""

from __future__ import annotations

import os
import queue
import threading
from pathlib import Path
from typing import Any

import cv2
import imageio_ffmpeg
import numpy as np
from PIL import Image

FONT = cv2.FONT_HERSHEY_SIMPLEX
LINE_PX = 16  # one text line of the strip (font scale 0.42)
GIF_FRAMES = 60  # a report's GIF: the episode's first GIF_FRAMES * GIF_STRIDE steps
GIF_STRIDE = 2


def _hwc(img: np.ndarray, chw: bool) -> np.ndarray:
    """uint8 HWC RGB from CHW (a sensor) or HWC (a render), grey or RGB or stacked RGB frames (the newest:
    the last 3)."""
    a = np.asarray(img)
    if a.ndim == 2:
        a = a[:, :, None]
    elif chw:
        a = a.transpose(1, 2, 0)
    if a.dtype != np.uint8:
        a = np.clip(a, 0, 255).astype(np.uint8)
    c = a.shape[2]
    if c == 1:
        return np.repeat(a, 3, axis=2)
    return np.ascontiguousarray(a[:, :, c - 3:] if c >= 3 else np.repeat(a[:, :, :1], 3, axis=2))


def text_panel(lines: list[str], height: int, width: int) -> np.ndarray:
    out = np.zeros((height, width, 3), np.uint8)
    for i, text in enumerate(lines[: max(1, height // LINE_PX)]):
        cv2.putText(out, text, (4, LINE_PX * (i + 1) - 4), FONT, 0.42, (235, 235, 235), 1, cv2.LINE_AA)
    return out


def panel(img: Any, height: int, title: str = "", chw: bool = True) -> np.ndarray:
    """One panel ``height`` pixels high: an image (``chw``: a sensor's CHW, else a render's HWC) scaled
    (nearest for small sensors, so pixels stay pixels) or a vector's values as text; ``title`` in its
    corner."""
    a = np.asarray(img)
    if a.ndim <= 1:
        vals = ", ".join(f"{float(v):.3g}" for v in a.reshape(-1)[:24])
        return text_panel([title, *[vals[i:i + 28] for i in range(0, len(vals), 28)]], height, 220)
    rgb = _hwc(a, chw)
    h, w = rgb.shape[:2]
    width = max(2, int(round(w * height / h)))
    inter = cv2.INTER_NEAREST if height >= h else cv2.INTER_AREA
    out = cv2.resize(rgb, (width, height), interpolation=inter)
    if title:
        cv2.putText(out, title, (4, 14), FONT, 0.42, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, title, (4, 14), FONT, 0.42, (255, 255, 0), 1, cv2.LINE_AA)
    return out


def sensor_panels(obs: Any, height: int) -> list[np.ndarray]:
    """A panel per sensor the agent sees (each key of a dict observation, in its order)."""
    if isinstance(obs, dict):
        return [panel(v, height, str(k)) for k, v in obs.items()]
    return [panel(obs, height, "sensor")]


def compose(panels: list[np.ndarray], lines: list[str], strip_lines: int = 2) -> np.ndarray:
    """Panels side by side over a text strip; width and height even (H.264's 4:2:0 needs it)."""
    row = np.concatenate(panels, axis=1)
    strip = text_panel(lines, LINE_PX * strip_lines + 4, row.shape[1])
    frame = np.concatenate([row, strip], axis=0)
    h, w = frame.shape[:2]
    return frame if h % 2 == 0 and w % 2 == 0 else np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)))


def side_by_side(left: np.ndarray, right: np.ndarray, gap: int = 4) -> np.ndarray:
    """Two composed frames next to each other (the shorter padded at the bottom), width even."""
    h = max(left.shape[0], right.shape[0])
    pad = lambda f: np.pad(f, ((0, h - f.shape[0]), (0, 0), (0, 0)))  # noqa: E731
    frame = np.concatenate([pad(left), np.full((h, gap, 3), 255, np.uint8), pad(right)], axis=1)
    return np.pad(frame, ((0, h % 2), (0, frame.shape[1] % 2), (0, 0)))


class Mp4Writer:
    """H.264 MP4 written atomically (module docstring); the frame size is fixed by the first frame.

    Frames go to ffmpeg from a thread of their own through a short queue, so the rollout does not wait
    on the pipe while the encoder is busy (it waits only when the queue is full)."""

    def __init__(self, path: str | Path, fps: float, keep_gif_frames: int = GIF_FRAMES * GIF_STRIDE):
        self.path, self.fps = Path(path), float(fps)
        self.tmp = self.path.with_name(f".{self.path.stem}.partial.mp4")
        self._gen = None
        self._queue: queue.Queue = queue.Queue(maxsize=32)
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None
        self.size: tuple[int, int] | None = None
        self.frames = 0
        self.keep = keep_gif_frames
        self.gif: list[np.ndarray] = []

    def write(self, frame: np.ndarray) -> None:
        if self._gen is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.size = (frame.shape[1], frame.shape[0])
            self._gen = imageio_ffmpeg.write_frames(
                str(self.tmp), self.size, fps=self.fps, codec="libx264", pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p", macro_block_size=2, quality=None,
                # ultrafast, one thread: an evaluation's frames are small, and the encoder must not take the
                # cores the rollout runs on (make bench: the time video adds to an evaluation)
                output_params=["-preset", "ultrafast", "-crf", "23", "-threads", "1", "-movflags", "+faststart"],
                ffmpeg_log_level="error")
            self._gen.send(None)
            self._thread = threading.Thread(target=self._pump, daemon=True)
            self._thread.start()
        elif (frame.shape[1], frame.shape[0]) != self.size:
            frame = cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
        if self._error is not None:
            raise self._error
        self._queue.put(np.ascontiguousarray(frame))
        if len(self.gif) < self.keep and self.frames % GIF_STRIDE == 0:
            self.gif.append(cv2.resize(frame, (frame.shape[1] // 2 // 2 * 2, frame.shape[0] // 2 // 2 * 2),
                                       interpolation=cv2.INTER_AREA))
        self.frames += 1

    def _pump(self) -> None:
        while (frame := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._gen.send(frame)
                except BaseException as exc:  # noqa: BLE001  (raised in the rollout's thread by write/close)
                    self._error = exc

    def _finish(self) -> None:
        self._queue.put(None)
        self._thread.join()
        self._gen.close()
        if self._error is not None:
            raise self._error

    def close(self) -> Path | None:
        """Finish the file and rename it into place; None if no frame was written."""
        if self._gen is None:
            return None
        try:
            self._finish()
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        if self._gen is not None:
            try:
                self._finish()
            except BaseException:  # noqa: BLE001  (aborting: the file is dropped either way)
                pass
            finally:
                self.tmp.unlink(missing_ok=True)

    def write_gif(self, path: str | Path) -> Path | None:
        """The kept frames (every GIF_STRIDE-th of the first ones, half size) as a looping GIF."""
        if not self.gif:
            return None
        path = Path(path)
        tmp = path.with_name(f".{path.stem}.partial.gif")
        # a fast octree palette per frame: Pillow's default median cut takes seconds for 60 frames
        frames = [Image.fromarray(f).quantize(64, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
                  for f in self.gif]
        frames[0].save(tmp, format="GIF", save_all=True, append_images=frames[1:], loop=0,
                       duration=int(round(1000.0 * GIF_STRIDE / self.fps)), optimize=False)
        os.replace(tmp, path)
        return path


def video_markdown(videos: list[dict], folder: str, caption: str) -> list[str]:
    """A report's video section: each video's GIF linked to its MP4 (``videos``: what a recorder wrote)."""
    if not videos:
        return []
    lines = ["## Videos", "", caption, ""]
    for v in videos:
        title = f"seed {v['seed']}: return {v['return']:.3g}, {v['frames']} steps"
        still = f"![{title}]({folder}/{v['gif']})" if v.get("gif") else title
        lines += [f"[{still}]({folder}/{v['mp4']})", ""]
    return lines


__all__ = ["Mp4Writer", "video_markdown", "compose", "panel", "sensor_panels", "side_by_side", "text_panel"]
