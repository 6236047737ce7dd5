"""VOC AP@0.5, matching and recall / precision at the operating threshold, on hand-computed cases."""

import numpy as np
import pytest

from pixelpilot.perception.box_metrics import Detections, average_precision, detection_metrics, match
from pixelpilot.perception.dataset import folds


def test_average_precision_by_hand():
    # 3 ground-truth boxes; detections by score: TP, FP, TP, FP, TP
    # recall 1/3, 1/3, 2/3, 2/3, 1; precision 1, 1/2, 2/3, 1/2, 3/5
    # envelope at recall steps: 1 (to 1/3), 2/3 (to 2/3), 3/5 (to 1) -> AP = (1 + 2/3 + 3/5) / 3
    ap = average_precision(np.array([0.9, 0.8, 0.7, 0.6, 0.5]), np.array([1, 0, 1, 0, 1], bool), 3)
    assert ap == pytest.approx((1 + 2 / 3 + 3 / 5) / 3)
    assert average_precision(np.array([0.9]), np.array([True]), 2) == pytest.approx(0.5)
    assert np.isnan(average_precision(np.zeros(0), np.zeros(0, bool), 0))


def test_match_takes_each_ground_truth_once_and_needs_iou_05_and_the_class():
    gt = np.array([[0, 0, 10, 10], [20, 20, 30, 30]], float)
    gl = np.array([1, 2])
    pred = np.array([[0, 0, 10, 10], [1, 0, 10, 10], [20, 20, 30, 30], [20, 20, 26, 30], [50, 50, 60, 60]], float)
    scores = np.array([0.9, 0.95, 0.8, 0.7, 0.6])
    labels = np.array([1, 1, 1, 2, 2])
    tp = match(pred, scores, labels, gt, gl)
    # the 0.95 box (IoU 0.9) takes gt 0 first, so the exact 0.9 box is a duplicate; box 2 has the wrong
    # class; box 3 has IoU 0.6 with gt 1; box 4 hits nothing
    assert tp.tolist() == [False, True, False, True, False]


def test_detection_metrics_recall_precision_at_the_threshold():
    gt_b = [np.array([[0, 0, 10, 10]], float), np.array([[0, 0, 10, 10], [20, 0, 30, 10]], float)]
    gt_l = [np.array([1]), np.array([1, 3])]
    pred = Detections(boxes=[np.array([[0, 0, 10, 10], [40, 40, 50, 50]], float), np.array([[20, 0, 30, 10]], float)],
                      scores=[np.array([0.9, 0.6]), np.array([0.3])], labels=[np.array([1, 1]), np.array([3])])
    m = detection_metrics(pred, gt_b, gt_l, (1, 2, 3), threshold=0.5)
    assert m["recall50"] == pytest.approx(1 / 3)          # only the 0.9 box passes the threshold and hits
    assert m["precision50"] == pytest.approx(1 / 2)       # the 0.6 box is a false positive
    assert m["ap50"][1] == pytest.approx(0.5)             # class 1: 2 gt, TP then FP -> 1 * 1/2
    assert m["ap50"][3] == pytest.approx(1.0)             # class 3: its only gt found (at score 0.3)
    assert np.isnan(m["ap50"][2])
    assert m["map50"] == pytest.approx(0.75)              # mean over classes with ground truth
    # per class at the threshold: class 1 found 1 of 2 (one false positive), class 3's box scored 0.3
    assert m["recall50_class"][1] == pytest.approx(1 / 2) and m["precision50_class"][1] == pytest.approx(1 / 2)
    assert m["recall50_class"][3] == 0.0 and np.isnan(m["precision50_class"][3])
    assert np.isnan(m["recall50_class"][2]) and m["gt_boxes_class"] == {1: 2, 2: 0, 3: 1}


def test_folds_are_disjoint_and_cover_the_seeds():
    fs = folds(np.repeat(np.arange(23), 4), 5)
    seen = np.concatenate(fs)
    assert len(fs) == 5 and sorted(seen.tolist()) == list(range(23)) and len(set(seen.tolist())) == 23
    assert all(len(set(a) & set(b)) == 0 for i, a in enumerate(fs) for b in fs[i + 1:])


def test_objects_below_min_height_are_dont_care_both_ways():
    gt_b = [np.array([[0, 0, 10, 20], [40, 0, 44, 5]], float)]       # a 20 px tall object and a 5 px one
    gt_l = [np.array([1, 2])]
    pred = Detections(boxes=[np.array([[0, 0, 10, 20],                  # finds the tall one
                                       [40, 0, 44, 5],                  # finds the small one: neither way
                                       [60, 0, 63, 4],                  # a small false alarm: neither way
                                       [80, 0, 90, 20]], float)],       # a tall false alarm: a false positive
                      scores=[np.array([0.9, 0.8, 0.7, 0.6])], labels=[np.array([1, 2, 3, 1])])
    every = detection_metrics(pred, gt_b, gt_l, (1, 2, 3), threshold=0.5)
    assert every["recall50"] == pytest.approx(1.0) and every["precision50"] == pytest.approx(2 / 4)
    tall = detection_metrics(pred, gt_b, gt_l, (1, 2, 3), threshold=0.5, min_height=8)
    assert tall["gt_boxes"] == 1 and tall["recall50"] == pytest.approx(1.0)
    assert tall["precision50"] == pytest.approx(1 / 2) and tall["detections"] == 2
    assert tall["ap50"][1] == pytest.approx(1.0) and np.isnan(tall["ap50"][2])   # class 2 has no object scored
    missed = detection_metrics(Detections([np.zeros((0, 4))], [np.zeros(0)], [np.zeros(0, int)]), gt_b, gt_l,
                               (1, 2, 3), min_height=8)
    assert missed["recall50"] == 0.0 and missed["gt_boxes"] == 1        # the small one is not a miss
