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

import fcntl
import os
import pickle
import queue
import struct
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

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
    # nearest up (pixels stay pixels); linear down to half, where it does not alias and costs a quarter
    # of INTER_AREA (the drone's 200 px view to 192: 0.3 against 1.3 ms a frame); area below half
    inter = cv2.INTER_NEAREST if height >= h else cv2.INTER_LINEAR if 2 * height >= h else cv2.INTER_AREA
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


def episode_frame(seen: Any, view: np.ndarray | None, lines: list[str], height: int) -> np.ndarray:
    """An evaluation's frame: a panel per sensor, the world's view beside them, the text strip below."""
    panels = sensor_panels(seen, height)
    if view is not None:
        panels.append(panel(view, height, "view", chw=False))
    return compose(panels, lines)


def perturbation_panels(seen: Any, true: Any, height: int) -> list[np.ndarray]:
    """|seen - true| of each image sensor, stretched so its largest difference is white."""
    pairs = seen.items() if isinstance(seen, dict) else [("sensor", seen)]
    out = []
    for key, x in pairs:
        t = true[key] if isinstance(true, dict) else true
        x, t = np.asarray(x), np.asarray(t)
        if x.dtype != np.uint8 or x.ndim != 3:
            continue
        d = np.abs(x.astype(np.int16) - t.astype(np.int16))
        peak = int(d.max())
        gain = 255.0 / peak if peak else 1.0
        out.append(panel(np.clip(d * gain, 0, 255).astype(np.uint8), height,
                         f"|{key} - true| x{gain:.0f}" if peak else f"{key}: untouched"))
    return out


def attack_frame(clean: tuple, attacked: tuple, height: int) -> np.ndarray:
    """An attack video's frame: the clean and the attacked step side by side. Each half is (what the
    agent saw, the text lines, the world's view); the attacked one also its true reading, whose
    difference from what the agent saw is drawn beside the sensors."""
    seen, lines, view = clean
    left = episode_frame(seen, view, lines, height)
    seen, lines, view, true = attacked
    panels = sensor_panels(seen, height) + perturbation_panels(seen, true, height)
    if view is not None:
        panels.append(panel(view, height, "view", chw=False))
    return side_by_side(left, compose(panels, lines))


# what a frame job names: the worker composes it (``frame``: one composed already)
FRAMES: dict[str, Callable[..., np.ndarray]] = {"frame": np.asarray, "episode": episode_frame,
                                                 "attack": attack_frame}


def _ffmpeg_command(exe: str, path: Path, size: tuple[int, int], fps: float) -> list[str]:
    """The MP4's ffmpeg: raw yuv420p frames on stdin (the worker converts them with OpenCV, far cheaper
    than ffmpeg's conversion from RGB)."""
    w, h = size
    # ultrafast, one thread: an evaluation's frames are small, and the encoder must not take the cores the
    # rollout runs on (make bench: the time video adds to an evaluation)
    return [exe, "-hide_banner", "-loglevel", "error", "-nostdin", "-y", "-f", "rawvideo", "-pix_fmt", "yuv420p",
            "-s", f"{w}x{h}", "-r", f"{fps:g}", "-i", "-", "-c:v", "libx264", "-preset", "ultrafast", "-crf", "23",
            "-threads", "1", "-pix_fmt", "yuv420p", "-movflags", "+faststart", "-f", "mp4", str(path)]


def _gif_command(exe: str, path: Path, size: tuple[int, int], fps: float) -> list[str]:
    """The GIF's ffmpeg, fed only the GIF's frames (every GIF_STRIDE-th of the first GIF_FRAMES * GIF_STRIDE):
    half size, one 64-colour palette. A second output of the MP4's ffmpeg instead would see every frame
    of the episode, and its trim filter costs time on each after the GIF is done."""
    w, h = size
    graph = (f"scale={w // 4 * 2}:{h // 4 * 2}:flags=area,"
             "split[a][b];[a]palettegen=max_colors=64:stats_mode=full[p];[b][p]paletteuse=dither=none")
    return [exe, "-hide_banner", "-loglevel", "error", "-nostdin", "-y", "-filter_threads", "1", "-f", "rawvideo",
            "-pix_fmt", "yuv420p", "-s", f"{w}x{h}", "-r", f"{fps / GIF_STRIDE:g}", "-i", "-", "-vf", graph,
            "-loop", "0", "-f", "gif", str(path)]


def _bigger_pipe(fd: int) -> None:
    """A 1 MiB pipe (Linux; 64 KiB otherwise): a few frames in flight before a writer waits."""
    try:
        fcntl.fcntl(fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), 1 << 20)
    except OSError:
        pass


class _Episode:
    """The worker's side of one video: its ffmpeg (and the GIF's, while the GIF takes frames), started at the
    first frame (which fixes the size)."""

    def __init__(self, exe: str, path: str, fps: float, gif: bool):
        self.exe, self.path, self.fps = exe, Path(path), fps
        self.tmp = self.path.with_name(f".{self.path.stem}.partial.mp4")
        self.tmp_gif = self.path.with_name(f".{self.path.stem}.partial.gif") if gif else None
        self.proc: subprocess.Popen | None = None
        self.gif: subprocess.Popen | None = None
        self.size: tuple[int, int] | None = None
        self.frames, self.error = 0, None

    def _start(self, cmd: list[str]) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _bigger_pipe(proc.stdin.fileno())
        return proc

    def add(self, frame: np.ndarray) -> None:
        if self.error is not None:
            return
        try:
            frame = np.asarray(frame, np.uint8)
            if self.proc is None:
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.size = (frame.shape[1], frame.shape[0])
                self.proc = self._start(_ffmpeg_command(self.exe, self.tmp, self.size, self.fps))
                if self.tmp_gif is not None:
                    self.gif = self._start(_gif_command(self.exe, self.tmp_gif, self.size, self.fps))
            elif (frame.shape[1], frame.shape[0]) != self.size:
                frame = cv2.resize(frame, self.size, interpolation=cv2.INTER_AREA)
            yuv = memoryview(cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2YUV_I420)).cast("B")
            self.proc.stdin.write(yuv)
            if self.gif is not None and self.frames % GIF_STRIDE == 0 and not self.gif.stdin.closed:
                self.gif.stdin.write(yuv)
                if self.frames // GIF_STRIDE == GIF_FRAMES - 1:
                    self.gif.stdin.close()  # the GIF has its frames: it is written while the episode goes on
            self.frames += 1
        except Exception as exc:  # noqa: BLE001  (reported when the video is closed)
            self.error = f"{type(exc).__name__}: {exc}"

    def _drop(self) -> None:
        for f in (self.tmp, self.tmp_gif):
            if f is not None:
                f.unlink(missing_ok=True)

    @staticmethod
    def _finish(proc: subprocess.Popen) -> str | None:
        """Close its input and wait: None, or ffmpeg's complaint."""
        try:
            proc.stdin.close()
        except OSError:
            pass
        err = proc.stderr.read().decode(errors="replace").strip()
        proc.stderr.close()
        return None if proc.wait() == 0 else err[-400:]

    def close(self) -> dict:
        """Finish and rename into place: {mp4, gif (or None), frames, error (or None)}."""
        out = {"mp4": None, "gif": None, "frames": self.frames, "error": self.error}
        if self.proc is None:
            return out
        for proc, name in ((self.gif, self.tmp_gif), (self.proc, self.tmp)):
            err = None if proc is None else self._finish(proc)
            if err is not None and out["error"] is None:
                out["error"] = f"ffmpeg failed writing {self.path.with_suffix(name.suffix)}: {err}"
        if out["error"] is not None:
            self._drop()
            return out
        if self.tmp_gif is not None and self.tmp_gif.is_file():
            os.replace(self.tmp_gif, self.path.with_suffix(".gif"))
            out["gif"] = str(self.path.with_suffix(".gif"))
        os.replace(self.tmp, self.path)
        out["mp4"] = str(self.path)
        return out

    def abort(self) -> None:
        for proc in (self.proc, self.gif):
            if proc is not None:
                proc.kill()
                proc.wait()
        self._drop()


def _read(stream) -> Any:
    head = stream.read(8)
    if len(head) < 8:
        return None
    (n,) = struct.unpack("<Q", head)
    return pickle.loads(stream.read(n))


def _send(stream, message: tuple) -> None:
    data = pickle.dumps(message, protocol=5)
    stream.write(struct.pack("<Q", len(data)) + data)
    stream.flush()


def worker_main(inp=None, out=None, exe: str | None = None) -> None:
    """The frame worker's loop (this file run as a script, ffmpeg's path its argument): messages from the
    recorder on stdin, one reply per closed video on stdout. ``("open", key, path, fps, gif)``,
    ``("frame", key, kind, args)`` (``FRAMES[kind](*args)``), ``("close", key)``, ``("abort", key)``; end of
    input aborts what is open."""
    cv2.setNumThreads(1)  # one core's worth: the rollout keeps the others
    inp, out = inp or sys.stdin.buffer, out or sys.stdout.buffer
    exe = exe or sys.argv[1]
    episodes: dict[int, _Episode] = {}
    while (msg := _read(inp)) is not None:
        op, key = msg[0], msg[1]
        if op == "open":
            episodes[key] = _Episode(exe, *msg[2:])
        elif op == "frame":
            ep = episodes[key]
            try:
                frame = FRAMES[msg[2]](*msg[3]) if ep.error is None else None
            except Exception as exc:  # noqa: BLE001  (reported when the video is closed)
                ep.error, frame = f"composing a frame: {type(exc).__name__}: {exc}", None
            if frame is not None:
                ep.add(frame)
        elif op == "close":
            _send(out, (key, episodes.pop(key).close()))
        elif op == "abort":
            episodes.pop(key).abort()
    for ep in episodes.values():
        ep.abort()


class FrameWorker:
    """A process of its own that composes the frames and feeds one ffmpeg per video (this file, run as a
    script: it imports OpenCV and numpy only, so it starts in a fraction of a second).

    The rollout only hands over what each frame is made of (the readings, the view, the text), a few
    kilobytes, pickled at once (so later steps cannot change them) and written to the worker's pipe in
    batches of up to BATCH_BYTES, so the thread that writes them wakes once a batch, not once a frame.
    Drawing and encoding run beside the rollout, on another core where there is one, and never hold the
    rollout's GIL, as a drawing thread in the rollout's own process did (what each design cost:
    docs/experiments/learners.md). :meth:`results` waits for the videos closed so far."""

    BATCH_BYTES = 256 << 10  # a batch is handed over when it holds this much, or a video opens or closes
    QUEUE = 64  # batches in flight to the worker (16 MiB at most)

    def __init__(self):
        self._proc: subprocess.Popen | None = None
        self._keys = 0
        self._pending: set[int] = set()
        self._replies: dict[int, dict] = {}
        self._cond = threading.Condition()
        self._log = None
        self._out: queue.Queue = queue.Queue(maxsize=self.QUEUE)
        self._batch: list[bytes] = []
        self._batch_bytes = 0
        self._error: BaseException | None = None
        self._threads: list[threading.Thread] = []

    def start(self) -> FrameWorker:
        """Start the worker now (it takes a fraction of a second that the rollout need not wait for:
        call this before making the envs)."""
        if self._proc is not None:
            return self
        # imported here, not at the top: the worker runs this file and is handed ffmpeg's path, so it
        # starts without imageio_ffmpeg (~0.05 s of CPU)
        import imageio_ffmpeg

        self._log = tempfile.TemporaryFile()
        # -I: this file's folder is not put on sys.path (its modules' names must not shadow others);
        # one OpenBLAS thread: the worker does no linear algebra, and numpy's import would start a BLAS
        # thread per core (start-up CPU taken from the rollout)
        self._proc = subprocess.Popen([sys.executable, "-I", str(Path(__file__).resolve()),
                                       imageio_ffmpeg.get_ffmpeg_exe()], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, stderr=self._log,
                                      env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
        _bigger_pipe(self._proc.stdin.fileno())
        # two threads that sleep in the pipe's write and read and hold the GIL only between them: one hands
        # the rollout's batches over (so a worker still starting does not stop the rollout), one collects
        # the replies (one per video)
        self._threads = [threading.Thread(target=self._deliver, daemon=True),
                         threading.Thread(target=self._collect, daemon=True)]
        for t in self._threads:
            t.start()
        return self

    def _deliver(self) -> None:
        while (data := self._out.get()) is not None:
            if self._error is None:
                try:
                    self._proc.stdin.write(data)
                    self._proc.stdin.flush()
                except (BrokenPipeError, OSError) as exc:
                    self._error = exc

    def _collect(self) -> None:
        while (reply := _read(self._proc.stdout)) is not None:
            with self._cond:
                self._replies[reply[0]] = reply[1]
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def _send(self, message: tuple) -> None:
        self.start()
        if self._error is not None:
            raise RuntimeError(f"the video worker stopped: {self._stderr()}")
        data = pickle.dumps(message, protocol=5)
        self._batch.append(struct.pack("<Q", len(data)) + data)
        self._batch_bytes += len(data) + 8
        if message[0] != "frame" or self._batch_bytes >= self.BATCH_BYTES:
            self._flush()

    def _flush(self) -> None:
        if self._batch:
            self._out.put(b"".join(self._batch))
            self._batch, self._batch_bytes = [], 0

    def _stderr(self) -> str:
        if self._log is None:
            return ""
        self._log.seek(0)
        return self._log.read().decode(errors="replace").strip()[-400:]

    def open(self, path: str | Path, fps: float, gif: bool = True) -> int:
        self._keys += 1
        self._send(("open", self._keys, str(path), float(fps), bool(gif)))
        return self._keys

    def frame(self, key: int, kind: str, *args: Any) -> None:
        """One frame of video ``key``: ``FRAMES[kind](*args)``, drawn in the worker."""
        self._send(("frame", key, kind, args))

    def close(self, key: int) -> None:
        """Finish video ``key`` (without waiting; :meth:`results` has the outcome)."""
        self._pending.add(key)
        self._send(("close", key))

    def abort(self, key: int) -> None:
        self._send(("abort", key))

    def results(self) -> dict[int, dict]:
        """key -> {mp4, gif, frames} of every video closed, once written (RuntimeError if one failed)."""
        if self._error is not None:
            raise RuntimeError(f"the video worker stopped: {self._stderr()}")
        with self._cond:
            while not self._pending <= self._replies.keys():
                if self._proc.poll() is not None and not self._pending <= self._replies.keys():
                    self._cond.wait(1.0)  # the collector may still be reading the last replies
                    if not self._pending <= self._replies.keys():
                        raise RuntimeError(f"the video worker stopped: {self._stderr()}")
                self._cond.wait(1.0)
            out = {k: self._replies[k] for k in self._pending}
        for r in out.values():
            if r["error"] is not None:
                raise RuntimeError(r["error"])
        return out

    def shutdown(self) -> None:
        """End the worker (videos not closed are dropped) and wait for it."""
        if self._proc is None:
            return
        self._out.put(None)
        self._threads[0].join()
        try:
            self._proc.stdin.close()
        except OSError:
            pass
        self._proc.wait()
        self._proc.stdout.close()
        self._log.close()
        self._proc = None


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


__all__ = ["FRAMES", "FrameWorker", "attack_frame", "compose", "episode_frame", "panel", "perturbation_panels",
           "sensor_panels", "side_by_side", "text_panel", "video_markdown", "worker_main"]


if __name__ == "__main__":  # the frame worker (FrameWorker): this file alone, without the package
    worker_main()
