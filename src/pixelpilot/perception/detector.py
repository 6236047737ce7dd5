"""The robot's object detector: torchvision's Faster R-CNN, trained from scratch (no downloaded
weights) on frames the road world renders, boxes from its segmentation render.

Architectures (``arch``):

* ``small`` (the default): torchvision's ``FasterRCNN`` (its RPN, RoIAlign, box head, losses and
  NMS) on a small conv backbone with stride-4 features fed by an FPN top-down path from stride 8,
  and anchors of 6-48 px. The rig's objects are 4-60 px at 160 x 80 (half of them under
  8 px tall), below the 32 px smallest anchor and the stride-16 features of the MobileNet models,
  which found none of them after 80 iterations from scratch. About 10 ms a frame on one CPU thread;
  mAP@0.5 0.69 on a held-out fold after 1,000 iterations (BENCHMARKS.md, "Robot");
* ``mobilenet_v3_large_320_fpn``: ``torchvision.models.detection.fasterrcnn_mobilenet_v3_large_320_fpn``
  (weights=None, weights_backbone=None), the low-resolution Faster R-CNN of torchvision;
* ``mobilenet_v3_small_fpn``: torchvision's ``FasterRCNN`` on a MobileNetV3-small FPN backbone
  (``backbone_utils.mobilenet_backbone``) with anchors 16-128 px: the lighter one for CPUs;
* ``tiny``: torchvision's ``FasterRCNN`` on a three-layer conv backbone (stride 8, 32 channels) with
  a 128-wide box head: for the tests (it overfits 8 frames in seconds) and smoke runs, not for use.

``min_size`` / ``max_size`` are torchvision's resize bounds: frames are resized so that their short
side is ``min_size`` (the default 160 keeps a 160 x 320 paper frame at its size; torchvision's 320
default would upsample it 2x and cost ~1.4x the time). Fewer RPN proposals than torchvision's
defaults (``proposals``) keep CPU inference near 0.1 s a frame.

Training: SGD with momentum, a linear warm-up then a cosine decay (``schedule``), random horizontal
flips, and optionally repeat-factor sampling (``repeat_threshold``: images with rare classes, here the
people, drawn more often; :func:`repeat_factors`); checkpoints in
safetensors (weights) + JSON (step, config), written atomically, so a killed run resumes from the
last one. ``predict`` returns numpy boxes, scores and labels per image.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.io import atomic_write, atomic_write_json, read_json

ARCHS = ("small", "mobilenet_v3_large_320_fpn", "mobilenet_v3_small_fpn", "tiny")
SCHEDULES = ("cosine", "constant")
WEIGHTS, META = "detector.safetensors", "detector.json"


@dataclass(frozen=True)
class DetectorConfig:
    arch: str = "small"
    num_classes: int = 4              # background + person, robot, obstacle
    min_size: int = 160
    max_size: int = 320
    proposals: int = 150              # RPN proposals kept per image at test time (torchvision: 1000)
    iterations: int = 300
    batch_size: int = 4
    lr: float = 0.02
    momentum: float = 0.9
    weight_decay: float = 1e-4
    warmup: int = 50
    schedule: str = "cosine"          # learning rate after the warm-up: cosine (decays to 0) or constant
    checkpoint_every: int = 100
    threshold: float = 0.5            # the operating score threshold
    threads: int = 1
    seed: int = 0
    repeat_threshold: float = 0.0     # repeat-factor sampling of training images (LVIS, Gupta et al. 2019):
                                      # images with rare classes drawn more often; 0: uniform

    def validate(self) -> None:
        if self.arch not in ARCHS:
            raise PixelpilotError(f"detector arch={self.arch!r} is invalid; pass one of: {', '.join(ARCHS)}")
        for name in ("num_classes", "min_size", "max_size", "proposals", "iterations", "batch_size",
                     "checkpoint_every", "threads"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < (0 if name == "iterations" else 1):
                raise PixelpilotError(f"detector {name}={v!r} is invalid; pass a positive integer")
        if self.schedule not in SCHEDULES:
            raise PixelpilotError(f"detector schedule={self.schedule!r} is invalid; pass one of: {', '.join(SCHEDULES)}")
        if not 0.0 < self.threshold < 1.0:
            raise PixelpilotError(f"detector threshold={self.threshold!r} is invalid; pass a number in (0, 1)")
        if not 0.0 <= self.repeat_threshold <= 1.0:
            raise PixelpilotError(f"detector repeat_threshold={self.repeat_threshold!r} is invalid; pass a number "
                                  "in [0, 1] (0: uniform sampling)")


def build_detector(cfg: DetectorConfig):
    """An untrained torchvision Faster R-CNN (no weights are downloaded)."""
    cfg.validate()
    from torchvision.models.detection import FasterRCNN, fasterrcnn_mobilenet_v3_large_320_fpn  # noqa: I001  # deferred: torchvision is slow to import
    from torchvision.models.detection.anchor_utils import AnchorGenerator
    from torchvision.models.detection.backbone_utils import mobilenet_backbone

    kw = dict(min_size=cfg.min_size, max_size=cfg.max_size, rpn_pre_nms_top_n_test=cfg.proposals,
              rpn_post_nms_top_n_test=cfg.proposals, rpn_pre_nms_top_n_train=2 * cfg.proposals,
              rpn_post_nms_top_n_train=cfg.proposals, box_batch_size_per_image=128, rpn_batch_size_per_image=128,
              box_detections_per_img=50)
    if cfg.arch == "mobilenet_v3_large_320_fpn":
        return fasterrcnn_mobilenet_v3_large_320_fpn(weights=None, weights_backbone=None,
                                                     num_classes=cfg.num_classes, **kw)
    if cfg.arch == "tiny":
        return _tiny(cfg, kw)
    if cfg.arch == "small":
        return _small(cfg, kw)
    backbone = mobilenet_backbone(backbone_name="mobilenet_v3_small", weights=None, fpn=True, trainable_layers=6)
    anchors = AnchorGenerator(((16, 32, 64, 128),) * 3, ((0.5, 1.0, 2.0),) * 3)
    return FasterRCNN(backbone, num_classes=cfg.num_classes, rpn_anchor_generator=anchors, **kw)


def _tiny(cfg: DetectorConfig, kw: dict):
    from torch import nn  # deferred: heavy
    from torchvision.models.detection import FasterRCNN  # deferred: torchvision is slow to import
    from torchvision.models.detection.anchor_utils import AnchorGenerator
    from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
    from torchvision.ops import MultiScaleRoIAlign

    def block(i, o):
        return [nn.Conv2d(i, o, 3, stride=2, padding=1), nn.GroupNorm(4, o), nn.ReLU(inplace=True)]

    backbone = nn.Sequential(*block(3, 16), *block(16, 32), *block(32, 32))
    backbone.out_channels = 32
    anchors = AnchorGenerator(((8, 16, 32, 64),), ((0.5, 1.0, 2.0),))
    pool = MultiScaleRoIAlign(["0"], 7, 2)
    return FasterRCNN(backbone, rpn_anchor_generator=anchors, box_roi_pool=pool,
                      box_head=TwoMLPHead(32 * 7 * 7, 128), box_predictor=FastRCNNPredictor(128, cfg.num_classes),
                      **kw)


def _small(cfg: DetectorConfig, kw: dict):
    from torch import nn  # deferred: heavy
    from torchvision.models.detection import FasterRCNN  # deferred: torchvision is slow to import
    from torchvision.models.detection.anchor_utils import AnchorGenerator
    from torchvision.models.detection.faster_rcnn import FastRCNNPredictor, TwoMLPHead
    from torchvision.ops import MultiScaleRoIAlign

    def conv(i, o, stride=1):
        return nn.Sequential(nn.Conv2d(i, o, 3, stride=stride, padding=1, bias=False), nn.BatchNorm2d(o),
                             nn.ReLU(inplace=True))

    class Backbone(nn.Module):
        """Stride-4 features (64 channels) for objects of 4-60 px: a stride-8 stage with a wider
        receptive field is upsampled and added to the stride-4 one (a two-level FPN top-down path).
        A third level (stride 16, anchors to 96 px) scored no better on a held-out fold (BENCHMARKS.md)."""

        out_channels = 64

        def __init__(self):
            super().__init__()
            self.s4 = nn.Sequential(conv(3, 32, 2), conv(32, 32), conv(32, 64, 2), conv(64, 64))
            self.s8 = nn.Sequential(conv(64, 128, 2), conv(128, 128), conv(128, 128))
            self.lateral = nn.Conv2d(128, 64, 1)
            self.smooth = conv(64, 64)

        def forward(self, x):
            c4 = self.s4(x)
            c8 = self.s8(c4)
            up = nn.functional.interpolate(self.lateral(c8), size=c4.shape[-2:], mode="nearest")
            return self.smooth(c4 + up)

    # sizes 6-48 px at stride 4; aspect h/w 0.33 (obstacles, robots side on) to 3 (people)
    anchors = AnchorGenerator(((6, 12, 24, 48),), ((0.33, 1.0, 3.0),))
    pool = MultiScaleRoIAlign(["0"], 7, 2)
    return FasterRCNN(Backbone(), rpn_anchor_generator=anchors, box_roi_pool=pool,
                      box_head=TwoMLPHead(64 * 7 * 7, 256), box_predictor=FastRCNNPredictor(256, cfg.num_classes),
                      **kw)


def _tensor(images: np.ndarray):
    import torch  # deferred: heavy

    return torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float().div_(255.0)


def save_detector(model, cfg: DetectorConfig, folder: Path, step: int, extra: dict | None = None) -> None:
    from safetensors.torch import save_file  # deferred: with torch

    folder = Path(folder)
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    atomic_write(folder / WEIGHTS, lambda p: save_file(state, str(p)))
    atomic_write_json(folder / META, {"config": asdict(cfg), "step": int(step), **(extra or {})})


def load_detector(folder: Path):
    """(model in eval mode, config, meta) from a folder written by :func:`save_detector`."""
    from safetensors.torch import load_file  # deferred: with torch

    folder = Path(folder)
    meta = read_json(folder / META, "detector checkpoint", "train one with `pixelpilot detect train`")
    if not (folder / WEIGHTS).is_file():
        raise PixelpilotError(f"{folder / WEIGHTS}: missing; train the detector with `pixelpilot detect train`")
    cfg = DetectorConfig(**meta["config"])
    model = build_detector(cfg)
    model.load_state_dict(load_file(str(folder / WEIGHTS)))
    return model.eval(), cfg, meta


def set_test_proposals(model, n: int) -> None:
    """Keep ``n`` RPN proposals per image after NMS at inference (the weights do not depend on it;
    torchvision's RegionProposalNetwork keeps its per-mode counts in ``_post_nms_top_n``). Fewer
    proposals make the RoI head's share of the time smaller."""
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise PixelpilotError(f"detector proposals={n!r} is invalid; pass a positive integer")
    model.rpn._post_nms_top_n["testing"] = n


def detector_finished(folder: Path, cfg: DetectorConfig) -> bool:
    """Whether ``folder`` holds a detector trained with ``cfg`` to its last iteration."""
    folder = Path(folder)
    if not (folder / META).is_file() or not (folder / WEIGHTS).is_file():
        return False
    try:
        meta = read_json(folder / META, "detector checkpoint", "delete the folder to train it again")
        return DetectorConfig(**meta["config"]) == cfg and int(meta.get("step", -1)) >= cfg.iterations
    except (PixelpilotError, TypeError, KeyError, ValueError):
        return False


def train_detector(images: np.ndarray, boxes: list[np.ndarray], labels: list[np.ndarray], cfg: DetectorConfig,
                   folder: Path | None = None, quiet: bool = True) -> tuple[object, list[float]]:
    """Train from scratch (or resume from ``folder``'s checkpoint); returns the model and the loss per
    iteration. Images (N, H, W, 3) uint8, boxes / labels per image."""
    import torch  # deferred: heavy
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    cfg.validate()
    torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    model, start, losses = build_detector(cfg), 0, []
    if folder is not None and (Path(folder) / META).is_file():
        old, old_cfg, meta = load_detector(folder)
        if old_cfg == cfg:
            model, start, losses = old, int(meta["step"]), list(meta.get("losses", []))
    model.train()
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.SGD(params, lr=cfg.lr, momentum=cfg.momentum, weight_decay=cfg.weight_decay)
    rng = np.random.default_rng([cfg.seed, start])
    has_box = np.array([len(b) > 0 for b in boxes])
    pool = np.flatnonzero(has_box) if has_box.any() else np.arange(len(images))
    weights = None
    if cfg.repeat_threshold > 0:
        r = repeat_factors(labels, cfg.repeat_threshold)[pool]
        weights = r / r.sum()
    W = images.shape[2]
    bar = Progress(TextColumn("[bold]detector"), BarColumn(), MofNCompleteColumn(), TextColumn("loss {task.fields[loss]}"),
                   TimeRemainingColumn(), disable=quiet)
    with bar:
        task = bar.add_task("train", total=cfg.iterations, completed=start, loss="-")
        for it in range(start, cfg.iterations):
            if weights is None:
                idx = rng.choice(pool, size=min(cfg.batch_size, len(pool)), replace=len(pool) < cfg.batch_size)
            else:
                idx = rng.choice(pool, size=cfg.batch_size, p=weights)
            flip = rng.random(len(idx)) < 0.5
            batch, targets = [], []
            for i, f in zip(idx, flip, strict=True):
                img, b = images[i], boxes[i].copy()
                if f:
                    img = img[:, ::-1]
                    b[:, [0, 2]] = W - b[:, [2, 0]]
                batch.append(img)
                targets.append({"boxes": torch.as_tensor(b, dtype=torch.float32).reshape(-1, 4),
                                "labels": torch.as_tensor(labels[i], dtype=torch.int64)})
            for g in opt.param_groups:
                g["lr"] = learning_rate(cfg, it)
            loss_dict = model(list(_tensor(np.stack(batch))), targets)
            loss = sum(loss_dict.values())
            if not torch.isfinite(loss):
                raise PixelpilotError(f"detector loss is not finite at iteration {it}; lower detector lr")
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, 10.0)
            opt.step()
            losses.append(float(loss.detach()))
            bar.update(task, completed=it + 1, loss=f"{np.mean(losses[-20:]):.3f}")
            if folder is not None and ((it + 1) % cfg.checkpoint_every == 0 or it + 1 == cfg.iterations):
                save_detector(model, cfg, folder, it + 1, {"losses": losses})
    return model.eval(), losses


def repeat_factors(labels: list[np.ndarray], threshold: float) -> np.ndarray:
    """LVIS's repeat factor per image (Gupta et al. 2019, detectron2's RepeatFactorTrainingSampler): with
    f_c the share of images that contain class c, r_c = max(1, sqrt(threshold / f_c)) and an image's
    factor is the largest r_c of its classes (1 for an image without boxes). Pure."""
    n = len(labels)
    classes = [np.unique(np.asarray(lb, dtype=np.int64)) for lb in labels]
    present = np.concatenate(classes) if n else np.zeros(0, dtype=np.int64)
    ids, counts = np.unique(present, return_counts=True)
    r_c = {int(c): max(1.0, math.sqrt(threshold / (k / n))) for c, k in zip(ids, counts, strict=True)}
    return np.array([max((r_c[int(c)] for c in cs), default=1.0) for cs in classes])


def learning_rate(cfg: DetectorConfig, it: int) -> float:
    """The learning rate of iteration ``it``: a linear warm-up over ``warmup`` iterations, then
    constant or a cosine decay to zero at ``iterations``."""
    warm = min(1.0, (it + 1) / max(cfg.warmup, 1))
    if cfg.schedule == "constant":
        return cfg.lr * warm
    return cfg.lr * warm * 0.5 * (1.0 + math.cos(math.pi * it / max(cfg.iterations, 1)))


def predict(model, images: np.ndarray, batch_size: int = 8) -> tuple[list, list, list]:
    """Boxes, scores, labels (numpy) per image of (N, H, W, 3) uint8 frames."""
    import torch  # deferred: heavy

    model.eval()
    out_b, out_s, out_l = [], [], []
    with torch.inference_mode():
        for i in range(0, len(images), batch_size):
            for o in model(list(_tensor(images[i: i + batch_size]))):
                out_b.append(o["boxes"].numpy())
                out_s.append(o["scores"].numpy())
                out_l.append(o["labels"].numpy())
    return out_b, out_s, out_l


def measure_fps(model, image: np.ndarray, threads: int, repeats: int = 5) -> float:
    """Frames per second of one-image inference on ``threads`` CPU threads (after one warm-up)."""
    import torch  # deferred: heavy

    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        predict(model, image[None])
        t0 = time.perf_counter()
        for _ in range(repeats):
            predict(model, image[None])
        return repeats / (time.perf_counter() - t0)
    finally:
        torch.set_num_threads(old)


def describe(cfg: DetectorConfig) -> str:
    return json.dumps(asdict(cfg))


__all__ = ["ARCHS", "DetectorConfig", "build_detector", "detector_finished", "load_detector", "measure_fps", "predict", "repeat_factors", "set_test_proposals",
           "save_detector", "train_detector"]
