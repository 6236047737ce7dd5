"""The world model and learning in imagination (issue 45): the model learns the moving dot; the
replay's context windows; imagined rollouts start from replay states and stop at termination; the
mixed batches; dream runs keep real counters real, resume after a kill, refuse bad dream: values."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
import torch

from dot_world import MOVES, SIZE, draw, step_dots
from pixelpilot.cli import main
from pixelpilot.config import config_from_dict, config_to_yaml
from pixelpilot.core import faults
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.dreams.frames import context_slots, model_batch, runs_from
from pixelpilot.dreams.imagine import MixedReplay, Starts, imagine, starts_from
from pixelpilot.dreams.accounting import moving_mse
from pixelpilot.dreams.world_model import ModelBatch, ModelSettings, ModelShape, Prediction, WorldModel, frame_mse
from pixelpilot.envs.pixels import RenderedObservation
from pixelpilot.replay.buffer import ReplayBuffer, ReplaySettings
from pixelpilot.tasks.common import dream_lines, train_config

SPACE = gym.spaces.Box(0, 255, (1, SIZE, SIZE), np.uint8)


def dots(n: int, rng: np.random.Generator) -> ModelBatch:
    pos = rng.integers(0, SIZE, (n, 2))
    actions = rng.integers(0, 4, n)
    nxt, reward, term = step_dots(pos, actions)
    return ModelBatch(draw(pos)[:, None], actions, reward, term, draw(nxt))


def test_the_conv_model_learns_the_moving_dot_to_low_one_step_error():
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    model = WorldModel(ModelShape(1, SIZE, SIZE, 1, 4), ModelSettings("conv", width=16, learning_rate=1e-3))
    for _ in range(120):
        model.train_step(dots(64, rng))
    ev = dots(512, np.random.default_rng(1))
    pred = model.predict(ev.context, ev.actions)
    err = np.mean((pred.next_frame / 255.0 - ev.next_frame / 255.0) ** 2)
    copy = np.mean((ev.context[:, -1] / 255.0 - ev.next_frame / 255.0) ** 2)
    assert copy == pytest.approx(0.0270, abs=5e-4)   # the dot moves in most rows: copying is wrong there
    assert err < 0.15 * copy
    # the lit pixel lands where the dynamics put it in nearly every row
    hit = (pred.next_frame.reshape(512, -1).argmax(1) == ev.next_frame.reshape(512, -1).argmax(1)).mean()
    assert hit > 0.95
    assert (pred.terminated == ev.terminated).mean() > 0.97


def test_the_moving_weight_counts_changed_pixels_more_and_the_moving_error_reads_only_them():
    last = torch.zeros(1, 1, 2, 2)
    target = torch.tensor([[[[1.0, 0.0], [0.0, 0.0]]]])     # one pixel of four changes
    pred = torch.tensor([[[[0.5, 0.5], [0.0, 0.0]]]])       # off by 0.5 on it and on one static pixel
    assert frame_mse(pred, target, last).item() == pytest.approx(0.5 / 4)
    # weight 3: the changed pixel counts 4, the others 1 -> (4 * 0.25 + 0.25) / 7
    assert frame_mse(pred, target, last, moving_weight=3.0).item() == pytest.approx(1.25 / 7)
    start = np.zeros((1, 1, 2, 2), np.uint8)
    real = np.array([[[[255, 0], [0, 0]]]], np.uint8)
    guess = np.array([[[[51, 255], [0, 0]]]], np.uint8)
    assert moving_mse(guess, real, start) == pytest.approx(0.8 ** 2)   # the static pixel's error is not counted
    assert moving_mse(guess, start, start) is None                    # nothing moved


def test_heads_trained_on_predicted_frames_read_the_frame_models_output():
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    seen = []
    model = WorldModel(ModelShape(1, SIZE, SIZE, 1, 4), ModelSettings("conv", width=8, heads_on="predicted"))
    model.heads.register_forward_hook(lambda mod, args, out: seen.append(args[2].detach().clone()))
    batch = dots(8, rng)
    model.train_step(batch)
    # a fresh conv model predicts "nothing moves": the heads saw the context's frame, not the real next one
    np.testing.assert_array_equal((seen[0] * 255).round().numpy(), batch.context[:, -1].astype(np.float32))
    assert not np.array_equal(batch.context[:, -1], batch.next_frame)


def stream(lengths: list[int], terminated: list[bool]) -> ReplayBuffer:
    """One env's replay of scripted episodes; frame value = 10 * episode + t."""
    replay = ReplayBuffer(SPACE, ReplaySettings(100, 1), verbose=False)
    for ep, (n, term) in enumerate(zip(lengths, terminated)):
        for t in range(n):
            frame = lambda v: np.full((1, 1, SIZE, SIZE), v, np.uint8)  # noqa: E731
            end = t == n - 1
            replay.add(frame(10 * ep + t), np.array([t % 4]), np.array([float(t)]), frame(10 * ep + t + 1),
                       np.array([end and term]), np.array([end and not term]))
    return replay


def test_a_context_window_ends_at_its_transition_and_repeats_the_episodes_first_frame():
    replay = stream([3, 4], [True, False])
    flat = replay.valid_indices()
    assert len(flat) == 7
    mb = model_batch(replay, flat, 3)
    # each row: the three frames ending at the transition's own, clamped at its episode's first frame
    assert mb.context[:, :, 0, 0, 0].tolist() == [[0, 0, 0], [0, 0, 1], [0, 1, 2],
                                                  [10, 10, 10], [10, 10, 11], [10, 11, 12], [11, 12, 13]]
    assert mb.next_frame[:, 0, 0, 0].tolist() == [1, 2, 3, 11, 12, 13, 14]
    assert mb.terminated.tolist() == [False, False, True, False, False, False, False]
    assert mb.rewards.tolist() == [0, 1, 2, 0, 1, 2, 3]
    # runs of 3 consecutive transitions inside one episode start at t=0 of each and t=1 of the second
    assert [int(replay.frames[""][0, f][0, 0, 0]) for f in runs_from(replay, flat, 3)] == [0, 10, 11]
    e, s = np.divmod(flat, replay.L)
    assert context_slots(replay, e, s, 1).tolist() == s[:, None].tolist()


class DotDynamics:
    """The moving dot's own dynamics behind the world model's predict(): exact dreams, so that what
    imagine() does with a model's ends can be counted by hand."""

    def predict(self, context: np.ndarray, actions: np.ndarray) -> Prediction:
        flat = context[:, -1, 0].reshape(len(context), -1).argmax(1)
        nxt, reward, term = step_dots(np.stack(np.divmod(flat, SIZE), 1), np.asarray(actions))
        return Prediction(draw(nxt), reward, term)


def toward_corner(obs: np.ndarray) -> np.ndarray:
    """Up while not on the top row, then left: row + col steps to the corner."""
    row = obs[:, 0].reshape(len(obs), -1).argmax(1) // SIZE
    return np.where(row > 0, 0, 2)


def test_imagined_rollouts_start_from_the_replay_states_and_stop_at_predicted_termination():
    real = ReplayBuffer(SPACE, ReplaySettings(200, 1, seed=3), verbose=False)
    rng = np.random.default_rng(0)
    pos = rng.integers(1, SIZE, (40, 2))
    for p in pos:  # 40 one-step episodes from scattered dots (truncated: the corner is never reached here)
        real.add(draw(p[None]), np.array([1]), np.array([0.0]), draw(np.clip(p + MOVES[1], 0, SIZE - 1)[None]),
                 np.array([False]), np.array([True]))
    flat = real.valid_indices()[:16]
    b = real.batch_at(flat)
    start = Starts(b.obs, b.obs[:, None], flat)
    horizon = 6
    dreams = ReplayBuffer(SPACE, ReplaySettings(16 * (horizon + 2), 16), verbose=False)
    stored = imagine(DotDynamics(), toward_corner, start, horizon, dreams)
    dist = pos[:16].sum(1)   # steps to the corner
    assert stored == int(np.minimum(dist, horizon).sum())
    for i in range(16):
        slots = np.flatnonzero(dreams.valid[i])
        assert len(slots) == min(dist[i], horizon)
        # the first imagined observation is the real state it started from
        np.testing.assert_array_equal(dreams.frames[""][i, slots[0]], b.obs[i])
        ended = slots[-1]
        assert dreams.terminated[i, ended] == (dist[i] <= horizon)
        assert dreams.ended[i, ended] and not dreams.ended[i, slots[:-1]].any()
        # a terminated rollout ends on the corner with the goal's reward
        if dist[i] <= horizon:
            assert dreams.frames[""][i, ended + 1, 0, 0, 0] == 255 and dreams.rewards[i, ended] == 1.0


def test_rollout_starts_are_real_replay_states_with_their_own_episodes_context():
    replay = stream([3, 4], [True, False])      # frame value = 10 * episode + t
    start = starts_from(replay, 64, 3)
    valid = set(replay.valid_indices().tolist())
    assert set(start.slots.tolist()) <= valid and len(set(start.slots.tolist())) > 3
    values = {f: int(replay.frames[""][0, f % replay.L][0, 0, 0]) for f in valid}
    for obs, context, slot in zip(start.obs, start.context, start.slots):
        v = values[int(slot)]
        assert obs[0, 0, 0] == v == context[-1, 0, 0, 0]       # the state is the slot's own frame
        first = 10 * (v // 10)                                  # its episode's first frame
        assert context[:, 0, 0, 0].tolist() == [max(first, v - 2), max(first, v - 1), v]


def test_a_mixed_draw_keeps_the_real_batch_and_interleaves_imagined_rows_batch_by_batch():
    real = stream([30], [False])
    dreams = stream([30], [True])
    dreams.frames[""][:] += 100   # imagined frames: 100 and up
    mixed = MixedReplay(real, lambda: dreams, 0.5, batch_size=4)
    one = mixed.sample(4)
    assert (one.obs[:4, 0, 0, 0] < 100).all() and (one.obs[4:, 0, 0, 0] >= 100).all() and len(one.actions) == 6
    assert (one.indices[4:] == -1).all() and (one.indices[:4] >= 0).all()
    three = mixed.sample(12)    # a training round's three batches at once: 4 real + 2 imagined each
    imagined = three.obs[:, 0, 0, 0] >= 100
    assert imagined.reshape(3, 6).tolist() == [[False] * 4 + [True] * 2] * 3
    assert mixed.imagined_sampled == 2 + 6 and len(mixed) == len(real)
    assert len(MixedReplay(real, lambda: None, 0.5, 4).sample(4).actions) == 4   # nothing dreamt yet


TOTAL = 1200


def dot_config(**dream):
    return config_from_dict({
        "name": "dot", "env": {"id": "dot_world:DotWorld-v0", "num_envs": 2},
        "network": {"name": "conv", "layers": [[8, 3, 1]], "fc_size": 32},
        "agent": {"learning_starts": 200, "batch_size": 16, "exploration_fraction": 0.5, "train_freq": 2},
        "replay": {"capacity": 2000},
        "train": {"total_timesteps": TOTAL, "log_interval": 200, "checkpoint_interval": 400, "torch_threads": 1,
                  "device": "cpu"},
        "eval": {"episodes": 2, "interval": 0},
        "dream": {"warmup_steps": 400, "interval": 200, "refit_interval": 400, "first_fit_steps": 40, "fit_steps": 10,
                  "rollouts": 8, "horizon": 5, "width": 16, "eval_transitions": 32, "eval_steps": 3, **dream},
    })


def rows(path):
    return [json.loads(x) for x in path.read_text().splitlines()]


def test_a_dreaming_run_counts_real_steps_only_and_logs_only_real_episodes(tmp_path):
    res = train_config(dot_config(), tmp_path / "run", quiet=True)
    assert res.env_steps == TOTAL
    progress = rows(tmp_path / "run" / "progress.jsonl")
    last = [r for r in progress if "phase" not in r][-1]
    assert last["step"] == TOTAL and last["dream_steps"] > 0 and last["imagined_sampled"] > 0
    sleeps = [r for r in progress if r.get("phase") == "sleep"]
    assert [r["step"] for r in sleeps] == [400, 600, 800, 1000]     # warmup, then every interval
    assert [r.get("model_fit_steps") for r in sleeps] == [40, None, 10, None]   # refit every 400 steps
    assert {"model_one_step_mse", "copy_one_step_mse", "model_k_step_mse", "reward_mae",
            "termination_accuracy"} <= set(sleeps[0])
    episodes = rows(tmp_path / "run" / "episodes.jsonl")
    # every logged episode is a real one: its steps are real steps, within the real budget
    assert len(episodes) == last["episodes"]
    assert TOTAL - 2 * 16 <= sum(e["length"] for e in episodes) <= TOTAL
    assert all(e["step"] <= TOTAL and e["length"] <= 16 for e in episodes)
    assert (tmp_path / "run" / "dream" / "continuations.png").stat().st_size > 0
    # the report page: a row per refit, the image beside it, and a task's report.md shows both
    page = (tmp_path / "run" / "dream" / "report.md").read_text()
    assert [line.split(" | ")[0] for line in page.splitlines() if line[:3] in ("| 4", "| 8")] == ["| 400", "| 800"]
    assert f"dream_steps {last['dream_steps']:,}" in page and "![real frames beside dreamed continuations]" \
        "(continuations.png)" in page
    assert dream_lines(tmp_path / "run", tmp_path)[-3] == "![real frames beside dreamed continuations](run/dream/" \
                                                          "continuations.png)"
    assert dream_lines(tmp_path / "elsewhere", tmp_path) == []


class Killed(BaseException):
    pass


def test_a_dreaming_run_resumes_after_a_kill_with_its_model_and_counters(tmp_path, monkeypatch):
    run = tmp_path / "run"
    faults.reset()
    monkeypatch.setenv(faults.ENV, "train.logged:5")   # the progress row at step 1000, after the 800 checkpoint

    def die(point):
        raise Killed(point)

    monkeypatch.setattr(faults, "action", die)
    with pytest.raises(Killed):
        train_config(dot_config(), run, quiet=True)
    monkeypatch.delenv(faults.ENV)
    faults.reset()
    before = json.loads((run / "checkpoints" / "latest.json").read_text())["step"]
    assert before == 800
    res = train_config(dot_config(), run, resume=True, quiet=True)
    assert res.env_steps == TOTAL
    sleeps = [r for r in rows(run / "progress.jsonl") if r.get("phase") == "sleep"]
    # the log was cut back to the checkpoint; the phase at 1000 ran again with the checkpoint's counters
    assert [r["step"] for r in sleeps] == [400, 600, 800, 1000]
    assert [r["dream_phases"] for r in sleeps] == [1, 2, 3, 4]
    assert [r["world_model_refits"] for r in sleeps] == [1, 1, 2, 2]
    # the resumed phase dreamt with the refit-2 model it reloaded, without fitting a new one
    assert "model_fit_steps" not in sleeps[-1] and sleeps[-1]["dream_phase_steps"] > 0
    assert "dream_skipped" not in sleeps[-1]
    # its report page lists the refits the checkpoint had, once each
    page = (run / "dream" / "report.md").read_text()
    assert [line.split(" | ")[0] for line in page.splitlines() if line[:3] in ("| 4", "| 8")] == ["| 400", "| 800"]


@pytest.mark.parametrize("dream, message", [
    ({"horizon": 0}, "'dream': horizon: Input should be greater than or equal to 1"),
    ({"kind": "gan"}, "'dream': kind: Input should be 'conv' or 'diffusion'"),
    ({"dream_rate": 1}, "unknown key 'dream_rate'"),
    ({"interval": 400, "refit_interval": 200}, "'dream': refit_interval=200 < interval=400"),
    ({"warmup_steps": 5000}, "dream.warmup_steps=5,000 >= train.total_timesteps=1,200"),
])
def test_bad_dream_values_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, dream, message):
    cfg = dot_config().model_dump(mode="json")
    cfg["dream"].update(dream)
    path = tmp_path / "c.yaml"
    path.write_text(json.dumps(cfg))
    out = tmp_path / "run"
    assert main(["train", "--config", str(path), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0, err
    assert not out.exists()


def test_dreams_refuse_pqn_and_non_image_observations(tmp_path, capsys):
    for overrides, message in ((["agent.algo=pqn"], "PQN rollouts in imagination are not built"),
                               (["env.id=CartPole-v1"], "the world model draws uint8 (C, H, W) images")):
        path = tmp_path / "c.yaml"
        path.write_text(config_to_yaml(dot_config()))
        args = ["train", "--config", str(path), "--out", str(tmp_path / "run"), "--quiet"]
        for o in overrides:
            args += ["--set", o]
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and err.count("\n") == 0, err


def test_a_rendered_env_is_a_uint8_chw_pixel_env_and_one_without_rgb_frames_is_refused():
    env = RenderedObservation(gym.make("CartPole-v1", render_mode="rgb_array"), size=40)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (1, 40, 40) and obs.dtype == np.uint8 and env.observation_space.contains(obs)
    assert obs.min() < 100 < obs.max()   # the cart and pole are drawn dark on white
    env.close()
    with pytest.raises(PixelpilotError, match="add render_mode: rgb_array to env.kwargs"):
        RenderedObservation(gym.make("CartPole-v1"))
