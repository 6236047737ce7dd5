"""The illumination report's videos are the protocol's own DQN sequences, recorded as they are played:
the task's metrics are bit for bit those of the same evaluation without videos."""

import json

import cv2
import numpy as np

from test_illum_task import _tiny_overrides

from pixelpilot.evaluation.record import VideoRequest
from pixelpilot.tasks.illumination import _evaluate_all
from pixelpilot.tasks.illumination.data import training_data
from pixelpilot.tasks.illumination.protocol import protocol_seeds
from pixelpilot.tasks.registry import TaskOptions, get_task
from pixelpilot.tasks.runner import load_task


class EveryPixel:
    """A controller whose action hangs on every pixel it is shown (the sum of the image, modulo the
    actions): a recorder that changed a reading, or a step, would change its sequence."""

    def __init__(self, n_actions: int):
        self.n = n_actions

    def act(self, obs, epsilon: float = 0.0, rng=None) -> np.ndarray:
        return np.asarray(obs).reshape(len(obs), -1).sum(axis=1, dtype=np.int64) % self.n


def test_recording_the_protocols_dqn_run_changes_no_figure(tmp_path, tiny_studio):
    sets = _tiny_overrides(tiny_studio[0])[1::2]  # the KEY=VALUE of each --set
    run = load_task(get_task("illumination"), TaskOptions(out=tmp_path / "out", overrides=sets, quiet=True))
    task, cfg = run.settings, run.train_cfg
    manifests, quality, data = training_data(cfg, task)
    policy = EveryPixel(3)  # decrease, no action, increase
    quiet = lambda *a: None  # noqa: E731
    plain, plain_traces, _ = _evaluate_all(task, manifests, quality, data, policy, quiet)
    request = VideoRequest(1, tmp_path / "videos")
    recorded, traces, _ = _evaluate_all(task, manifests, quality, data, policy, quiet, request.recorder)
    videos = request.finish()
    assert json.dumps(recorded, sort_keys=True) == json.dumps(plain, sort_keys=True)  # every float, bit for bit
    for name in plain_traces:
        for group in plain_traces[name]:
            for a, b in zip(plain_traces[name][group], traces[name][group], strict=True):
                assert (a.actions == b.actions).all() and (a.level_index == b.level_index).all()
    assert len({int(a) for a in plain_traces["dqn"]["test"][0].actions}) > 1  # it reacts to what it sees
    # the DQN's first sequence (the first test vehicle's), one frame a step
    (seed,) = protocol_seeds(1, task.eval_seed)
    assert [(v["seed"], v["frames"]) for v in videos] == [(seed, task.eval_iterations)]
    cap = cv2.VideoCapture(str(tmp_path / "videos" / videos[0]["mp4"]))
    n = 0
    while cap.read()[0]:
        n += 1
    assert n == task.eval_iterations and (tmp_path / "videos" / videos[0]["gif"]).is_file()
