"""Detection metrics at IoU 0.5: PASCAL VOC average precision (all-point interpolation) per class and
its mean (mAP@0.5), and recall / precision at one operating score threshold.

Matching (VOC): per image and class, detections in descending score order each take the unmatched
ground-truth box of the same class with the highest IoU if that IoU >= 0.5 (a true positive), else
they are false positives. IoU comes from ``torchvision.ops.box_iou``.

Small objects (``min_height``, KITTI's convention: its benchmark scores only objects at least 25 of
375 px tall and ignores smaller ones): ground-truth boxes shorter than ``min_height`` px are
"don't care". They count neither as found nor as missed, and a detection that does not match a
kept object but overlaps a don't-care one at IoU >= 0.5, or is itself shorter than ``min_height``,
counts neither as a true nor as a false positive. ``min_height=0`` scores every object. Neither torchmetrics nor
pycocotools is installed here; the AP below is the VOC 2010+ definition, checked by hand-computed
cases in tests/robot/test_box_metrics.py.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def box_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, M) IoU of [x0, y0, x1, y1] boxes (torchvision.ops.box_iou)."""
    import torch  # deferred: torch is heavy and only the detector needs it
    from torchvision.ops import box_iou as tv_box_iou  # deferred: torchvision is slow to import

    if len(a) == 0 or len(b) == 0:
        return np.zeros((len(a), len(b)))
    return tv_box_iou(torch.as_tensor(a, dtype=torch.float32), torch.as_tensor(b, dtype=torch.float32)).numpy()


@dataclass
class Detections:
    """Per image: boxes (N, 4), scores (N,), labels (N,)."""

    boxes: list[np.ndarray]
    scores: list[np.ndarray]
    labels: list[np.ndarray]


def match(pred_boxes, pred_scores, pred_labels, gt_boxes, gt_labels, iou: float = 0.5) -> np.ndarray:
    """(N,) True where a detection of one image is a true positive (VOC greedy matching by score)."""
    tp = np.zeros(len(pred_boxes), dtype=bool)
    if len(pred_boxes) == 0 or len(gt_boxes) == 0:
        return tp
    ious = box_iou(pred_boxes, gt_boxes)
    taken = np.zeros(len(gt_boxes), dtype=bool)
    for i in np.argsort(-np.asarray(pred_scores), kind="stable"):
        cand = np.where((gt_labels == pred_labels[i]) & ~taken, ious[i], -1.0)
        j = int(np.argmax(cand))
        if cand[j] >= iou:
            tp[i], taken[j] = True, True
    return tp


def score_detections(pred_boxes, pred_scores, pred_labels, gt_boxes, gt_labels, iou: float = 0.5,
                     min_height: float = 0.0) -> tuple[np.ndarray, np.ndarray, int]:
    """(tp, counted, n_gt) of one image: VOC matching against the ground truth at least
    ``min_height`` tall; ``counted`` is False for the detections that only meet don't-care objects
    (or are shorter than ``min_height``) and so count neither way; ``n_gt`` the objects scored."""
    pred_boxes, gt_boxes = np.asarray(pred_boxes).reshape(-1, 4), np.asarray(gt_boxes).reshape(-1, 4)
    small = (gt_boxes[:, 3] - gt_boxes[:, 1]) < min_height
    tp = match(pred_boxes, pred_scores, pred_labels, gt_boxes[~small], np.asarray(gt_labels)[~small], iou)
    counted = np.ones(len(pred_boxes), dtype=bool)
    if min_height > 0 and len(pred_boxes):
        short = (pred_boxes[:, 3] - pred_boxes[:, 1]) < min_height
        near = (box_iou(pred_boxes, gt_boxes[small]).max(axis=1) >= iou) if small.any() else np.zeros(len(tp), bool)
        counted = tp | ~(short | near)
    return tp, counted, int((~small).sum())


def average_precision(scores: np.ndarray, tp: np.ndarray, n_gt: int) -> float:
    """VOC all-point interpolated AP of one class from all its detections (scores, TP flags)."""
    if n_gt == 0:
        return float("nan")
    order = np.argsort(-np.asarray(scores), kind="stable")
    hits = np.asarray(tp, dtype=np.float64)[order]
    ctp, cfp = np.cumsum(hits), np.cumsum(1.0 - hits)
    recall = ctp / n_gt
    precision = ctp / np.maximum(ctp + cfp, 1e-12)
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[0.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]          # precision envelope
    steps = np.flatnonzero(r[1:] != r[:-1])
    return float(np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


def detection_metrics(pred: Detections, gt_boxes: list[np.ndarray], gt_labels: list[np.ndarray],
                      classes: tuple[int, ...], threshold: float = 0.5, iou: float = 0.5,
                      min_height: float = 0.0) -> dict:
    """mAP@0.5 over the classes with ground truth, per-class AP, and recall@0.5 / precision of the
    detections scoring >= ``threshold`` (the operating point), pooled over classes and per class
    (``recall50_class``, ``precision50_class``; matches are by class); objects shorter
    than ``min_height`` px are don't-care (module docstring)."""
    per_class: dict[int, tuple[list, list]] = {c: ([], []) for c in classes}
    n_gt = {c: 0 for c in classes}
    tp_op = fp_op = 0
    tp_c = {c: 0 for c in classes}
    fp_c = {c: 0 for c in classes}
    for pb, ps, pl, gb, gl in zip(pred.boxes, pred.scores, pred.labels, gt_boxes, gt_labels, strict=True):
        tp, counted, _ = score_detections(pb, ps, pl, gb, gl, iou, min_height)
        tall = (np.asarray(gb).reshape(-1, 4)[:, 3] - np.asarray(gb).reshape(-1, 4)[:, 1]) >= min_height
        for c in classes:
            k = (pl == c) & counted
            per_class[c][0].append(ps[k])
            per_class[c][1].append(tp[k])
            n_gt[c] += int(np.sum((gl == c) & tall))
        keep = ps >= threshold
        tp_k, counted_k, _ = score_detections(pb[keep], ps[keep], pl[keep], gb, gl, iou, min_height)
        tp_op += int(tp_k.sum())
        fp_op += int((~tp_k & counted_k).sum())
        for c in classes:
            is_c = pl[keep] == c
            tp_c[c] += int((tp_k & is_c).sum())
            fp_c[c] += int((~tp_k & counted_k & is_c).sum())
    aps = {c: average_precision(np.concatenate(s) if s else np.zeros(0), np.concatenate(t) if t else np.zeros(0),
                                n_gt[c]) for c, (s, t) in per_class.items()}
    valid = [v for v in aps.values() if np.isfinite(v)]
    total_gt = sum(n_gt.values())
    return {"map50": float(np.mean(valid)) if valid else float("nan"),
            "ap50": {int(c): v for c, v in aps.items()},
            "recall50": tp_op / total_gt if total_gt else float("nan"),
            "precision50": tp_op / (tp_op + fp_op) if tp_op + fp_op else float("nan"),
            "recall50_class": {int(c): tp_c[c] / n_gt[c] if n_gt[c] else float("nan") for c in classes},
            "precision50_class": {int(c): tp_c[c] / (tp_c[c] + fp_c[c]) if tp_c[c] + fp_c[c] else float("nan")
                                  for c in classes},
            "gt_boxes_class": {int(c): int(n_gt[c]) for c in classes},
            "threshold": float(threshold), "gt_boxes": int(total_gt), "detections": int(tp_op + fp_op)}


__all__ = ["Detections", "average_precision", "box_iou", "detection_metrics", "match", "score_detections"]
