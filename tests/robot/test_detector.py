"""The detector's training loop overfits 8 rendered frames (loss falls, the boxes are found), its
checkpoint resumes, and the detect command answers bad input with one line and exit 2."""

import numpy as np
import pytest

from pixelpilot.cli import main
from pixelpilot.perception.box_metrics import Detections, detection_metrics
from pixelpilot.perception.dataset import render_frames
from pixelpilot.perception.detector import DetectorConfig, load_detector, predict, train_detector

SMALL = dict(cameras=2, camera_width=160, camera_height=80, camera_spacing_deg=30.0, vehicles=8, pedestrians=2)


@pytest.mark.slow
def test_detector_training_overfits_8_frames(tmp_path):
    fs = render_frames(SMALL, range(6), steps_per_seed=12, every=3, cameras="all")
    keep = np.array([i for i in range(len(fs)) if len(fs.boxes[i])][:8])
    assert len(keep) == 8
    fs = fs.subset(keep)
    cfg = DetectorConfig(arch="tiny", min_size=80, max_size=160, iterations=400, batch_size=4, lr=0.02, warmup=5,
                         checkpoint_every=200, threads=1)
    model, losses = train_detector(fs.images, fs.boxes, fs.labels, cfg, tmp_path / "det")
    assert np.mean(losses[-10:]) < 0.4 * np.mean(losses[:10])           # the loss falls
    b, s, lab = predict(model, fs.images)
    m = detection_metrics(Detections(b, s, lab), fs.boxes, fs.labels, (1, 2, 3), threshold=0.1)
    assert m["map50"] >= 0.3                                              # the boxes are found (IoU >= 0.5)
    again, cfg2, meta = load_detector(tmp_path / "det")
    assert cfg2 == cfg and meta["step"] == 400


def test_detect_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    assert main(["detect", "train", "--out", str(tmp_path / "d"), "--set", "task.detector.arch=resnet9000",
                 "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "arch='resnet9000'" in err and "pass one of" in err
    assert main(["detect", "eval", "--out", str(tmp_path / "none"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "frames.npz" in err
    assert main(["detect", "train", "--out", str(tmp_path / "d"), "--fold", "7", "--quiet"]) == 2
    assert "--fold 7" in capsys.readouterr().err
    assert main(["run", "robot", "--out", str(tmp_path / "r"), "--set", "env.kwargs.camras=8", "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "camras" in err
    assert not (tmp_path / "r" / "metrics.json").exists()
