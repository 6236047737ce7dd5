"""A second stage behind the face detector: where exactly in its crop the face is.

The face finder (:mod:`.face_finder`) reads the agent's 84 px frame, so its box centre
is a few source pixels off the face (~1.5 px on held-out frames, 3-4 px along DRL episodes, where the
face is close and large), and a DQN trained on crops cut around the face's true place changes its
action on 2 px shifts (BENCHMARKS.md, "The face view"). Cascades of coarse detection and fine
regression are the usual answer (MTCNN, Zhang et al. 2016: a last stage refines the box on a crop
at full resolution). Here: a small CNN reads the ``side`` px crop of the ``face_view_source`` render
cut around the detector's centre and regresses the face centre's offset from the crop's middle, in
source pixels; the view is cut again around the corrected centre.

* **data** (:func:`render_refiner_crops`): along the scripted controller's paths (half random actions,
  as the detector's data), crops around the episode's face moved by up to ``max_offset`` px, labelled
  with the true offset (rounding and the frame's edge included);
* **model** (:class:`FaceRefiner`): 3 strided convs and a linear layer, output ``tanh`` x ``max_offset``;
* **training** (:func:`train_refiner`): Adam, Huber loss, random crops drawn afresh from the pool each
  step; safetensors + JSON, written atomically; :func:`refine` returns offsets for a batch of crops.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write, atomic_write_json, read_json
from pixelpilot.worlds.active_shooting.baselines import ScriptedController
from pixelpilot.worlds.active_shooting.camera import crop_around
from pixelpilot.worlds.active_shooting.env import ActiveShootingEnv

WEIGHTS, META = "refiner.safetensors", "refiner.json"


@dataclass(frozen=True)
class RefinerConfig:
    side: int = 64                # the crop it reads (the env's face_view)
    max_offset: float = 10.0      # training crops moved by up to this many source px per axis
    frames: int = 3000            # rendered frames of the training people
    crops_per_frame: int = 4
    steps: int = 3000
    batch_size: int = 64
    lr: float = 1e-3
    width: int = 32               # channels of the first conv (then 2x, 2x)
    seed: int = 0
    threads: int = 1

    def validate(self) -> None:
        for name in ("side", "frames", "crops_per_frame", "steps", "batch_size", "width", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise PixelpilotError(f"face refiner {name}={v!r} is invalid; pass a positive integer")
        if not 0 < self.max_offset < self.side / 2:
            raise PixelpilotError(f"face refiner max_offset={self.max_offset!r} is invalid; pass a number in "
                                  f"(0, {self.side / 2:g}) (half the crop)")
        if not self.lr > 0:
            raise PixelpilotError(f"face refiner lr={self.lr!r} is invalid; pass a positive number")


def crop_offset(true: tuple[float, float], centre: tuple[float, float], side: int, width: int, height: int
                ) -> tuple[tuple[int, int], tuple[float, float]]:
    """The origin (column, row) :func:`crop_around` gives a ``side`` crop of a ``width`` x ``height``
    frame centred on ``centre``, and ``true``'s offset from that crop's middle. Pure."""
    c0 = int(np.clip(round(centre[0] - side / 2), 0, width - side))
    r0 = int(np.clip(round(centre[1] - side / 2), 0, height - side))
    return (c0, r0), (true[0] - (c0 + side / 2), true[1] - (r0 + side / 2))


def render_refiner_crops(env_kwargs: dict, cfg: RefinerConfig, p_random: float = 0.5, max_steps: int = 60
                         ) -> tuple[np.ndarray, np.ndarray]:
    """(crops (N, 3, side, side) uint8, offsets (N, 2) float32): ``cfg.frames`` frames of
    ``ActiveShooting-v0`` with its face view on, ``cfg.crops_per_frame`` crops each around the
    episode's face moved uniformly by up to ``max_offset`` px per axis (frames whose face is off the
    render or turned away are skipped)."""
    cfg.validate()
    env = ActiveShootingEnv(**{**env_kwargs, "max_steps": max_steps, "shaping": 0.0, "shaping_angle": 0.0,
                               "face_view_jitter": 0})
    s = env.settings
    if not s.face_view:
        env.close()
        raise PixelpilotError("the face refiner's data needs the face view; set env.kwargs.face_view (e.g. 64)")
    ctrl, rng = ScriptedController(s), np.random.default_rng([cfg.seed, 7])
    crops, offsets = [], []
    try:
        env.reset(seed=cfg.seed)
        episode = frames = 0
        while frames < cfg.frames:
            slot = env._slot
            true = env.world.face_pixel(slot)
            src = env.source_frame
            if env.world.face_boxes(slot, s.size)[1] >= 0:
                frames += 1
                for _ in range(cfg.crops_per_frame):
                    shift = rng.uniform(-cfg.max_offset, cfg.max_offset, 2)
                    centre = (true[0] + shift[0], true[1] + shift[1])
                    _, off = crop_offset(true, centre, cfg.side, src.shape[2], src.shape[1])
                    crops.append(crop_around(src, centre, cfg.side))
                    offsets.append(off)
            a = ctrl(env.ground_truth()) if rng.random() >= p_random else int(rng.integers(9))
            _, _, term, trunc, _ = env.step(a)
            if term or trunc:
                episode += 1
                env.reset(seed=cfg.seed + 1000 * episode + 1)
    finally:
        env.close()
    return np.stack(crops), np.asarray(offsets, np.float32)


def build_refiner(cfg: RefinerConfig):
    """An untrained :class:`FaceRefiner`."""
    from torch import nn  # deferred: heavy

    class FaceRefiner(nn.Module):
        """uint8 crops (B, 3, side, side) -> offsets (B, 2) of the face centre from the crop's middle (px)."""

        def __init__(self):
            super().__init__()
            w = cfg.width

            def conv(i, o):
                return [nn.Conv2d(i, o, 3, stride=2, padding=1), nn.ReLU(inplace=True)]

            self.body = nn.Sequential(*conv(3, w), *conv(w, 2 * w), *conv(2 * w, 2 * w), *conv(2 * w, 2 * w),
                                      nn.Flatten())
            h = cfg.side
            for _ in range(4):     # each conv halves the side, rounding up
                h = (h + 1) // 2
            n = 2 * w * h * h
            self.head = nn.Sequential(nn.Linear(n, 128), nn.ReLU(inplace=True), nn.Linear(128, 2))
            self.scale = float(cfg.max_offset)

        def forward(self, x):
            return self.scale * self.head(self.body(x.float().div(255.0) - 0.5)).tanh()

    return FaceRefiner()


def save_refiner(model, cfg: RefinerConfig, folder: Path, extra: dict | None = None) -> None:
    from safetensors.torch import save_file  # deferred: with torch

    folder = Path(folder)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    atomic_write(folder / WEIGHTS, lambda p: save_file(state, str(p)))
    atomic_write_json(folder / META, {"config": asdict(cfg), **(extra or {})})


def load_refiner(folder: Path):
    """(model in eval mode, config, meta) from a folder written by :func:`save_refiner`."""
    from safetensors.torch import load_file  # deferred: with torch

    folder = Path(folder)
    fix = "delete the folder to train the face refiner again"
    meta = read_json(folder / META, "face refiner", fix)
    if not (folder / WEIGHTS).is_file():
        raise PixelpilotError(f"{folder / WEIGHTS}: missing; {fix}")
    try:
        cfg = RefinerConfig(**meta["config"])
        cfg.validate()
        model = build_refiner(cfg)
        model.load_state_dict(load_file(str(folder / WEIGHTS)))
    except PixelpilotError:
        raise
    except Exception as exc:  # noqa: BLE001  (a damaged file: safetensors and torch raise their own kinds)
        raise PixelpilotError(f"{folder}: the face refiner does not load ({type(exc).__name__}); {fix}") from None
    return model.eval(), cfg, meta


def refiner_finished(folder: Path, cfg: RefinerConfig) -> bool:
    try:
        meta = read_json(Path(folder) / META, "face refiner", "")
        return RefinerConfig(**meta["config"]) == cfg and (Path(folder) / WEIGHTS).is_file()
    except (PixelpilotError, TypeError, KeyError, ValueError):
        return False


def train_refiner(crops: np.ndarray, offsets: np.ndarray, cfg: RefinerConfig, folder: Path | None = None,
                  quiet: bool = True):
    """(model in eval mode, loss per step): Adam on Huber loss over minibatches drawn from the crops;
    saved to ``folder`` at the end (a few minutes on one core: a killed run trains it again)."""
    import torch  # deferred: heavy
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    cfg.validate()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    model = build_refiner(cfg).train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    rng = np.random.default_rng([cfg.seed, 11])
    x_all, y_all = torch.from_numpy(np.ascontiguousarray(crops)), torch.from_numpy(np.asarray(offsets, np.float32))
    losses: list[float] = []
    t0 = time.perf_counter()
    bar = Progress(TextColumn("[bold]face refiner"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("loss {task.fields[loss]}"), TimeRemainingColumn(), disable=quiet)
    with bar:
        task = bar.add_task("train", total=cfg.steps, loss="-")
        for step in range(cfg.steps):
            for g in opt.param_groups:   # cosine decay to a tenth
                g["lr"] = cfg.lr * (0.1 + 0.9 * 0.5 * (1 + np.cos(np.pi * step / cfg.steps)))
            idx = torch.from_numpy(rng.integers(0, len(x_all), cfg.batch_size))
            loss = torch.nn.functional.huber_loss(model(x_all[idx]), y_all[idx], delta=1.0)
            opt.zero_grad()
            loss.backward()
            opt.step()
            losses.append(float(loss.detach()))
            bar.update(task, completed=step + 1, loss=f"{np.mean(losses[-50:]):.3f}")
    model.eval()
    if folder is not None:
        save_refiner(model, cfg, folder, {"losses_last": losses[-100:], "seconds": round(time.perf_counter() - t0, 1)})
    return model, losses


def refine(model, crops: np.ndarray) -> np.ndarray:
    """Offsets (k, 2) float64 (column, row; source px) of the face centre from each crop's middle."""
    import torch  # deferred: heavy

    if len(crops) == 0:
        return np.zeros((0, 2))
    with torch.inference_mode():
        return model(torch.from_numpy(np.ascontiguousarray(crops))).double().numpy()


__all__ = ["RefinerConfig", "build_refiner", "crop_offset", "load_refiner", "refine", "refiner_finished",
           "render_refiner_crops", "save_refiner", "train_refiner"]
