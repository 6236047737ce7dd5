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


def test_learning_rate_warms_up_then_decays_by_cosine_to_zero():
    from pixelpilot.perception.detector import learning_rate

    cfg = DetectorConfig(arch="tiny", iterations=100, lr=0.02, warmup=10)
    lrs = np.array([learning_rate(cfg, i) for i in range(100)])
    assert lrs[0] == pytest.approx(0.02 * 0.1 * 0.5 * (1 + np.cos(0.0)))          # 1/10 of the warm-up
    assert np.argmax(lrs) == 9                                                      # the warm-up ends at 10
    assert np.all(np.diff(lrs[9:]) < 0) and lrs[-1] < 0.001 * 0.02 * 100            # then falls towards zero
    assert lrs[50] == pytest.approx(0.02 * 0.5)                                     # half way: half the rate
    flat = DetectorConfig(arch="tiny", iterations=100, lr=0.02, warmup=10, schedule="constant")
    assert [learning_rate(flat, i) for i in (9, 50, 99)] == [0.02, 0.02, 0.02]
    with pytest.raises(Exception, match="schedule='step'"):
        DetectorConfig(arch="tiny", schedule="step").validate()


def test_detector_heatmap_in_a_sync_vector_env_matches_the_single_env_wrapper():
    import gymnasium as gym

    from pixelpilot.core.errors import PixelpilotError
    from pixelpilot.perception.detector import build_detector
    from pixelpilot.perception.observation import DetectorHeatmapObservation, DetectorHeatmapVector

    kw = dict(SMALL, camera_width=64, camera_height=32, obs_width=32, obs_height=16, max_frames=40)
    model = build_detector(DetectorConfig(arch="tiny", min_size=32, max_size=64)).eval()   # untrained: some boxes
    vec = DetectorHeatmapVector(gym.vector.SyncVectorEnv([lambda: gym.make("pixelpilot/Robot-v0", **kw)] * 2),
                                model, threshold=0.01)
    single = [DetectorHeatmapObservation(gym.make("pixelpilot/Robot-v0", **kw), model, 0.01) for _ in range(2)]
    raw, _ = vec.env.reset(seed=[3, 4])
    obs, _ = vec.reset(seed=[3, 4])
    one = [e.reset(seed=s)[0] for e, s in zip(single, (3, 4), strict=True)]
    for _ in range(3):
        obs, *_ = vec.step(np.array([0, 1]))
        one = [e.step(a)[0] for e, a in zip(single, (0, 1), strict=True)]
    assert obs.shape == raw.shape and obs.dtype == np.uint8
    np.testing.assert_array_equal(obs, np.stack(one))                  # one batch == one env at a time
    assert obs[:, 3].max() > 0                                         # the detector's boxes are in the channel
    vec.close()
    for e in single:
        e.close()
    with pytest.raises(PixelpilotError, match="Robot-v0 with detection_channel=true"):
        DetectorHeatmapVector(gym.vector.SyncVectorEnv([lambda: gym.make("CartPole-v1")]), model)


def test_repeat_factors_by_hand():
    from pixelpilot.perception import detector as det

    # 10 images: class 3 in all, class 2 in 5, class 1 (people) in 1, one image without boxes
    labels = [np.array([3, 3])] * 4 + [np.array([3, 2])] * 4 + [np.array([2, 3]), np.array([1, 3]), np.array([])]
    labels = [np.asarray(lb, dtype=np.int64) for lb in labels]
    n = len(labels)                     # 11 images: f_3 = 10/11, f_2 = 5/11, f_1 = 1/11
    r = det.repeat_factors(labels, 0.5)
    assert r[:4] == pytest.approx([1.0] * 4)                               # sqrt(0.5 / (10/11)) < 1 -> 1
    assert r[4:9] == pytest.approx([np.sqrt(0.5 * n / 5)] * 5)             # 1.049
    assert r[9] == pytest.approx(np.sqrt(0.5 * n / 1))                     # 2.345: the rare class wins
    assert r[10] == 1.0                                                     # no boxes
    assert np.all(det.repeat_factors(labels, 0.01) == 1.0)                  # a low threshold repeats nothing
    with pytest.raises(Exception, match="repeat_threshold=2"):
        DetectorConfig(arch="tiny", repeat_threshold=2).validate()


@pytest.mark.slow
def test_fold_detectors_trained_in_parallel_processes_equal_the_ones_trained_in_turn(tmp_path):
    from safetensors.numpy import load_file

    from pixelpilot.perception.dataset import folds, save_frames
    from pixelpilot.perception.detector import detector_finished
    from pixelpilot.tasks.robot import train_folds_in_parallel
    from pixelpilot.tasks.robot.config import RobotTaskConfig

    fs = render_frames({**SMALL, "camera_width": 64, "camera_height": 32}, range(4), steps_per_seed=4, every=2)
    save_frames(fs, tmp_path / "frames.npz")
    task = RobotTaskConfig(folds=2, detector_workers=2,
                           detector={"arch": "tiny", "min_size": 32, "max_size": 64, "iterations": 3, "batch_size": 2,
                                     "warmup": 1})
    seed_folds = folds(range(4), 2)
    said = []
    seconds = train_folds_in_parallel(tmp_path, tmp_path / "frames.npz", seed_folds, task, said.append)
    assert said[0].startswith("training 2 fold detectors, 2 at a time") and sorted(seconds) == [0, 1]
    for k, held in enumerate(seed_folds):
        cfg = task.detector.detector_config(seed=k)
        assert detector_finished(tmp_path / "detector" / f"fold{k}", cfg)
        train = fs.subset(~np.isin(fs.seeds, held))
        train_detector(train.images, train.boxes, train.labels, cfg, tmp_path / "again" / f"fold{k}")
        a = load_file(str(tmp_path / "detector" / f"fold{k}" / "detector.safetensors"))
        b = load_file(str(tmp_path / "again" / f"fold{k}" / "detector.safetensors"))
        assert a.keys() == b.keys() and all(np.array_equal(a[n], b[n]) for n in a)
    said.clear()
    assert train_folds_in_parallel(tmp_path, tmp_path / "frames.npz", seed_folds, task, said.append) == {}
    assert said == []                                          # finished folds are not trained again
