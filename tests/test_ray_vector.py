"""env.vectorization: ray: the same frames, rewards, terminations, truncations and infos as sync, step
by step with the same seeds (autoreset included), a gymnasium VectorEnv, and the same training run."""

import json
import time

import gymnasium as gym
import numpy as np
import pytest
from probe_runs import probe_config

from pixelpilot.config import config_from_dict, load_config
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.envs import autoreset_mode, make_vector_env
from pixelpilot.envs.ray_vector import RayVectorEnv, merge_infos, shard_sizes
from pixelpilot.training.loop import train


def assert_same_infos(a: dict, b: dict):
    assert a.keys() == b.keys()
    for k in b:
        if isinstance(b[k], dict):
            assert_same_infos(a[k], b[k])
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
            assert a[k].dtype == b[k].dtype, k


def lockstep(env_id, n, steps, kwargs, actors, batch="sync", seed=11):
    cfg = lambda mode: load_config(None, [f"env.id={env_id}", f"env.num_envs={n}", f"env.vectorization={mode}",  # noqa: E731
                                          f"env.kwargs={json.dumps(kwargs)}"]
                                   + ([f"env.ray_actors={actors}", f"env.ray_batch={batch}"] if mode == "ray" else []))
    ray_env, sync = make_vector_env(cfg("ray").env), make_vector_env(cfg("sync").env)
    ends = 0
    try:
        assert isinstance(ray_env, gym.vector.VectorEnv) and isinstance(ray_env, RayVectorEnv)
        assert autoreset_mode(ray_env) == autoreset_mode(sync) == "next_step"
        assert ray_env.observation_space == sync.observation_space and ray_env.action_space == sync.action_space
        (o1, i1), (o2, i2) = ray_env.reset(seed=seed), sync.reset(seed=seed)
        np.testing.assert_array_equal(o1, o2)
        check_infos = assert_same_infos if batch == "sync" else lambda a, b: None  # a native batch has its own
        check_infos(i1, i2)
        rng = np.random.default_rng(0)
        for t in range(steps):
            a = rng.integers(0, sync.single_action_space.n, n)
            r1, r2 = ray_env.step(a), sync.step(a)
            for x, y, what in zip(r1[:4], r2[:4], ("frames", "rewards", "terminations", "truncations")):
                np.testing.assert_array_equal(x, y, err_msg=f"{what} at step {t}")
                assert np.asarray(x).dtype == np.asarray(y).dtype, what
            check_infos(r1[4], r2[4])
            ends += int(np.sum(r2[2] | r2[3]))
        if batch != "sync":  # a native batch has its own reset options (PixelProbe's ignores reset_mask)
            return ends
        # a partial reset with seeds per env, then more steps
        mask = np.arange(n) % 2 == 0
        (o1, i1), (o2, i2) = (e.reset(seed=list(range(100, 100 + n)), options={"reset_mask": mask})
                              for e in (ray_env, sync))
        np.testing.assert_array_equal(o1, o2)
        check_infos(i1, i2)
        for _ in range(3):
            a = rng.integers(0, sync.single_action_space.n, n)
            np.testing.assert_array_equal(ray_env.step(a)[0], sync.step(a)[0])
    finally:
        ray_env.close()
        sync.close()
    return ends


def test_ray_actors_give_syncs_frames_rewards_and_autoresets(ray_local):
    # 5 envs on 2 actors (shards of 3 and 2), 20-step episodes: 4 rounds of autoreset in 90 steps
    ends = lockstep("pixelpilot/PixelProbe-v0", 5, 90, {"size": 16, "episode_length": 20}, actors=2)
    assert ends >= 20


def test_native_batches_in_actors_give_syncs_frames(ray_local):
    assert lockstep("pixelpilot/PixelProbe-v0", 4, 45, {"size": 16, "episode_length": 10}, actors=2, batch="native") >= 8


def test_the_mujoco_drone_world_renders_the_same_frames_in_actors(ray_local):
    lockstep("pixelpilot/ActiveShooting-v0", 2, 12, {"size": 32}, actors=2)


@pytest.mark.slow  # two short trainings (~5 s): the frame tests above carry the fast tier
def test_training_on_ray_actors_is_the_same_run_as_sync(ray_local, tmp_path):
    results = {}
    for mode in ("sync", "ray"):
        data = probe_config(1, total=600).model_dump(mode="json")
        data["env"].update(vectorization=mode, num_envs=4, **({"ray_actors": 2} if mode == "ray" else {}))
        data["train"]["log_interval"] = 200
        train(config_from_dict(data), tmp_path / mode, quiet=True)
        rows = [json.loads(x) for x in (tmp_path / mode / "progress.jsonl").read_text().splitlines()]
        results[mode] = [(r["step"], r["episode_return"], r["loss"]) for r in rows]
    assert results["ray"] == results["sync"] and len(results["sync"]) >= 3


def test_infos_merge_into_the_vector_layout():
    a = {"x": np.array([1, 2]), "_x": np.array([True, True]), "d": {"y": np.array([0.5, 1.5]),
                                                                   "_y": np.array([True, False])}}
    b = {"z": np.array([None, "s"], dtype=object), "_z": np.array([False, True])}
    m = merge_infos([(0, a), (2, b)], 4)
    np.testing.assert_array_equal(m["x"], [1, 2, 0, 0])
    np.testing.assert_array_equal(m["_x"], [True, True, False, False])
    assert list(m["z"]) == [None, None, None, "s"] and list(m["_z"]) == [False, False, False, True]
    np.testing.assert_array_equal(m["d"]["y"], [0.5, 1.5, 0, 0])
    assert shard_sizes(5, 2) == [3, 2] and shard_sizes(4, 4) == [1, 1, 1, 1]


def test_bad_ray_settings_are_one_line(ray_local):
    with pytest.raises(Exception, match="env.ray_actors=5 is more than env.num_envs=4"):
        load_config(None, ["env.vectorization=ray", "env.num_envs=4", "env.ray_actors=5"])
    with pytest.raises(Exception, match="read with env.vectorization: ray only"):
        load_config(None, ["env.ray_actors=2", "env.num_envs=4"])
    with pytest.raises(PixelpilotError, match="the Ray cluster has 2"):
        RayVectorEnv("pixelpilot/PixelProbe-v0", 3, 3)
    with pytest.raises(PixelpilotError, match="cannot make"):
        make_vector_env(load_config(None, ["env.id=pixelpilot/Nope-v0", "env.vectorization=ray"]).env)
    env = RayVectorEnv("pixelpilot/PixelProbe-v0", 2, 2, {"size": 16})
    env.reset(seed=0)
    ray_local.kill(env.actors[1])  # an actor that dies mid-run: one line, not Ray's traceback
    with pytest.raises(PixelpilotError, match="an env actor died"):
        for _ in range(100):  # ray.kill is asynchronous: a step sent at once may still be served
            env.step(np.zeros(2, dtype=np.int64))
            time.sleep(0.05)
    env.close()
