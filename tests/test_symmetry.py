"""The picture's eight symmetries, the actions they turn, and training on turned transitions."""

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import pixel_toy  # noqa: F401  (registers PixelToy-v0)
from pixelpilot.config import config_from_dict
from pixelpilot.core.errors import PixelpilotError
from pixelpilot.core.symmetry import (INVARIANT_KEY, MOVES_KEY, SYMMETRIES_KEY, action_permutations, declared_action_table, dihedral,
                                      turn_move)
from pixelpilot.replay.buffer import Batch
from pixelpilot.training.augment import augment_batch, symmetry_augment, turn_samples
from pixelpilot.worlds.navigation.env import MOVES4, MOVES8, NavigationEnv, NavigationVectorEnv


def test_the_permutations_by_hand():
    perm = action_permutations(MOVES4)                       # up, down, left, right
    assert perm[0].tolist() == [0, 1, 2, 3]
    assert perm[1].tolist() == [2, 3, 1, 0]                  # turned a quarter left: up -> left, left -> down
    assert perm[2].tolist() == [1, 0, 3, 2]                  # half a turn: every move reversed
    assert perm[4].tolist() == [0, 1, 3, 2]                  # mirrored left to right: left <-> right
    assert turn_move((-1, 1), 1) == (-1, -1)                 # up-right turned a quarter left: up-left
    p8 = action_permutations(MOVES8)
    assert all(sorted(row) == list(range(8)) for row in p8) and len({tuple(r) for r in p8}) == 8
    with pytest.raises(ValueError, match="not closed"):
        action_permutations([(-1, 0), (0, 1)])
    with pytest.raises(ValueError, match="same move"):
        action_permutations([(0, 0), (0, 0)])


def test_dihedral_numpy_and_torch_agree_and_reject_non_square():
    x = np.arange(2 * 3 * 5 * 5, dtype=np.uint8).reshape(2, 3, 5, 5).repeat(4, axis=0)
    k = np.arange(8)
    y = dihedral(x, k)
    assert len({t.tobytes() for t in y}) == 8 and np.array_equal(y[0], x[0])
    assert np.array_equal(y[1], np.rot90(x[1], 1, axes=(1, 2))) and np.array_equal(y[4], x[4][..., ::-1])
    assert np.array_equal(dihedral(torch.from_numpy(x), torch.from_numpy(k)).numpy(), y)
    with pytest.raises(ValueError, match="square"):
        dihedral(np.zeros((1, 3, 4, 5)), [1])


def _agent_cell(frame: np.ndarray, cell: int) -> tuple[int, int]:
    ys, xs = np.nonzero((frame[2] == 255) & (frame[0] == 0))   # the blue marker
    return int(ys.min()) // cell, int(xs.min()) // cell


@pytest.mark.parametrize("actions,size,grid", [(4, 16, 8), (8, 84, 12)])
def test_a_turned_move_is_the_turned_action_in_the_world(actions, size, grid):
    """Step the world, turn both frames: the marker moved as the permuted action moves it."""
    env = NavigationEnv(size=size, grid=grid, actions=actions, obstacles=(0, 0), min_goal_distance=1)
    moves = env.metadata[MOVES_KEY]
    perm = action_permutations(moves)
    cell = size // grid
    for a in range(actions):
        s, _ = env.reset(seed=a)
        env.pos = (grid // 2, grid // 2)                     # inside: no wall in any direction
        s = env._draw()
        s2, *_ = env.step(a)                                  # the marker is drawn over the goal too
        for k in range(8):
            (y0, x0), (y1, x1) = _agent_cell(dihedral(s[None], [k])[0], cell), _agent_cell(dihedral(s2[None], [k])[0], cell)
            assert (y1 - y0, x1 - x0) == moves[perm[k, a]], (a, k)
    assert NavigationVectorEnv(num_envs=2, size=16, grid=8).metadata[MOVES_KEY] == tuple(map(tuple, MOVES4.tolist()))


def test_augment_batch_turns_each_sample_and_keeps_the_rest():
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 255, (64, 3, 6, 6), dtype=np.uint8)
    nxt = rng.integers(0, 255, (64, 3, 6, 6), dtype=np.uint8)
    acts = rng.integers(0, 4, 64)
    b = Batch(obs, acts, rng.random(64).astype(np.float32), np.ones(64, np.float32), nxt,
              np.ones(64, np.float32), np.arange(64), np.zeros(64, bool))
    perm = action_permutations(MOVES4)
    out = augment_batch(b, perm, np.random.default_rng(1))
    k = np.random.default_rng(1).integers(0, 8, 64)          # the draws augment_batch made
    assert len(set(k.tolist())) == 8
    for i in range(64):
        assert np.array_equal(out.obs[i], dihedral(obs[i:i + 1], [k[i]])[0])
        assert np.array_equal(out.next_obs[i], dihedral(nxt[i:i + 1], [k[i]])[0])
        assert out.actions[i] == perm[k[i], acts[i]]
    assert out.rewards is b.rewards and out.demo is b.demo and np.array_equal(b.obs, obs)


def test_turn_samples_turns_pqn_minibatches_as_replay_batches_are_turned():
    rng = np.random.default_rng(0)
    obs = torch.as_tensor(rng.integers(0, 255, (32, 3, 6, 6), dtype=np.uint8))
    acts = torch.as_tensor(rng.integers(0, 4, 32))
    perm = action_permutations(MOVES4)
    out_obs, out_acts = turn_samples(obs, acts, perm, np.random.default_rng(1))
    k = np.random.default_rng(1).integers(0, 8, 32)
    assert out_acts.dtype == acts.dtype and isinstance(out_obs, torch.Tensor)
    assert torch.equal(out_obs, dihedral(obs, k)) and torch.equal(out_acts, torch.as_tensor(perm[k, acts.numpy()]))
    np_obs, np_acts = turn_samples(obs.numpy(), acts.numpy(), perm, np.random.default_rng(1))
    assert np.array_equal(np_obs, out_obs.numpy()) and np.array_equal(np_acts, out_acts.numpy())


def test_an_env_without_moves_is_a_one_line_error(tmp_path, capsys):
    envs = gym.make_vec("pixel_toy:PixelToy-v0", num_envs=2, vectorization_mode="sync")
    with pytest.raises(PixelpilotError, match="does not declare the moves"):
        symmetry_augment(envs, np.random.default_rng(0), "PixelToy-v0")
    envs.close()
    from pixelpilot.cli import main

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump({"env": {"id": "pixel_toy:PixelToy-v0", "num_envs": 2},
                                    "network": {"name": "conv", "layers": [[4, 3, 1]], "fc_size": 16},
                                    "train": {"total_timesteps": 64}, "eval": {"interval": 0}}))
    out = tmp_path / "run"
    assert main(["train", "--config", str(path), "--out", str(out), "--quiet", "--set", "agent.symmetry_augment=true"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "does not declare the moves" in err and not out.exists()


def test_the_group_average_is_exactly_equivariant():
    from pixelpilot.models import GroupAveraged

    torch.manual_seed(0)
    net = torch.nn.Sequential(torch.nn.Flatten(), torch.nn.Linear(3 * 6 * 6, 4))   # no symmetry of its own
    perm = action_permutations(MOVES4)
    avg = GroupAveraged(net, perm)
    x = torch.rand(5, 3, 6, 6)
    q = avg(x)
    assert not torch.allclose(net(x), q)
    for j in range(8):
        turned = avg(dihedral(x, torch.full((5,), j)))
        assert torch.allclose(turned[:, torch.from_numpy(perm[j])], q, atol=1e-6), j
    assert list(avg.state_dict()) == [f"q.{k}" for k in net.state_dict()]              # no weights of its own


def test_a_run_that_averages_acts_and_is_evaluated_on_the_average(tmp_path):
    from pixelpilot.evaluation.policy import load_policy
    from pixelpilot.models import GroupAveraged
    from pixelpilot.training.loop import train

    cfg = config_from_dict({
        "env": {"id": "pixelpilot/Navigation-v0", "num_envs": 4, "vectorization": "native",
                "kwargs": {"size": 16, "grid": 8, "max_steps": 16}},
        "network": {"name": "conv", "layers": [[8, 3, 1]], "fc_size": 16},
        "agent": {"symmetry_augment": True, "symmetry_average": True, "learning_starts": 64, "batch_size": 16},
        "replay": {"capacity": 1000},
        "train": {"total_timesteps": 400, "torch_threads": 1, "checkpoint_interval": 400},
        "eval": {"episodes": 1, "interval": 0},
    })
    result = train(cfg, tmp_path / "run", quiet=True)
    assert isinstance(result.learner.acting_q, GroupAveraged)
    policy = load_policy(tmp_path / "run")
    assert isinstance(policy.network, GroupAveraged)
    obs = np.random.default_rng(0).integers(0, 255, (3, 3, 16, 16), dtype=np.uint8)
    q = policy.q_values(obs)
    plain = policy.learner.q(torch.from_numpy(obs)).detach().numpy()
    assert q.shape == (3, 4) and not np.allclose(q, plain)
    from pixelpilot.deploy.onnx import export_onnx
    from pixelpilot.deploy.serve import OnnxPolicy

    export_onnx(tmp_path / "run", tmp_path / "nav.onnx")                              # the field runs the average too
    np.testing.assert_allclose(OnnxPolicy(tmp_path / "nav.onnx").q_values(obs), q, rtol=1e-4, atol=1e-5)


def test_pqn_turns_its_minibatches_and_acts_on_the_average(tmp_path, monkeypatch):
    import pixelpilot.training.augment as augment
    from pixelpilot.models import GroupAveraged
    from pixelpilot.training.loop import train

    calls = []

    def counting(obs, actions, perm, rng, transforms=None, still=()):
        calls.append(len(actions))
        return turn_samples(obs, actions, perm, rng, transforms, still)

    monkeypatch.setattr(augment, "turn_samples", counting)
    cfg = config_from_dict({
        "env": {"id": "pixelpilot/Navigation-v0", "num_envs": 8, "vectorization": "native",
                "kwargs": {"size": 16, "grid": 8, "max_steps": 16}},
        "network": {"name": "conv", "layers": [[8, 3, 1]], "fc_size": 16, "layer_norm": True},
        "agent": {"algo": "pqn", "symmetry_augment": True, "symmetry_average": True, "num_steps": 8,
                  "num_minibatches": 4, "update_epochs": 2},
        "train": {"total_timesteps": 256, "torch_threads": 1, "checkpoint_interval": 256},
        "eval": {"episodes": 1, "interval": 0},
    })
    result = train(cfg, tmp_path / "run", quiet=True)
    assert isinstance(result.learner.acting_q, GroupAveraged)
    assert len(calls) == result.learner.num_updates >= 4 * 2 * 4          # >= 4 rollouts x 2 epochs x 4 minibatches
    assert sum(calls) >= 256 * 2                                          # every real transition, once per epoch


class _Mirrored(gym.Env):
    """A tiny env that declares only the mirror (transform 4): actions 0 = left, 1 = right, 2 = stay."""

    def __init__(self, declared=None, space=None, invariant=None):
        self.metadata = {SYMMETRIES_KEY: {4: (1, 0, 2)} if declared is None else declared}
        if invariant is not None:
            self.metadata[INVARIANT_KEY] = invariant
        self.observation_space = space or gym.spaces.Dict(
            {"frame": gym.spaces.Box(0, 255, (3, 6, 8), np.uint8), "face": gym.spaces.Box(0, 255, (3, 4, 4), np.uint8)})
        self.action_space = gym.spaces.Discrete(3)


def test_a_declared_mirror_only_turns_dict_pictures_by_the_mirror():
    from pixelpilot.models import GroupAveraged

    table = declared_action_table(_Mirrored(), "agent.symmetry_augment")
    assert table.transforms.tolist() == [0, 4] and table.perm.tolist() == [[0, 1, 2], [1, 0, 2]]
    rng = np.random.default_rng(0)
    obs = {"frame": rng.integers(0, 255, (32, 3, 6, 8), dtype=np.uint8),       # not square: a mirror needs none
           "face": rng.integers(0, 255, (32, 3, 4, 4), dtype=np.uint8)}
    nxt = {k: v[::-1].copy() for k, v in obs.items()}
    acts = rng.integers(0, 3, 32)
    b = Batch(obs=obs, actions=acts, rewards=np.zeros(32, np.float32), next_obs=nxt,
              discounts=np.ones(32, np.float32), weights=np.ones(32, np.float32),
              indices=np.arange(32))
    out = augment_batch(b, table.perm, np.random.default_rng(1), table.transforms)
    flipped = np.random.default_rng(1).integers(0, 2, 32).astype(bool)        # the rows augment_batch drew
    assert 0 < flipped.sum() < 32
    for key in obs:
        np.testing.assert_array_equal(out.obs[key][flipped], obs[key][flipped][..., ::-1])
        np.testing.assert_array_equal(out.obs[key][~flipped], obs[key][~flipped])
        np.testing.assert_array_equal(out.next_obs[key][flipped], nxt[key][flipped][..., ::-1])
    np.testing.assert_array_equal(out.actions, np.where(flipped, np.array([1, 0, 2])[acts], acts))

    class TwoViews(torch.nn.Module):                                           # no symmetry of its own
        def __init__(self):
            super().__init__()
            self.a, self.b = torch.nn.Linear(3 * 6 * 8, 3), torch.nn.Linear(3 * 4 * 4, 3)

        def forward(self, x):
            return self.a(x["frame"].flatten(1)) + self.b(x["face"].flatten(1))

    torch.manual_seed(0)
    net = TwoViews()
    avg = GroupAveraged(net, table.perm, table.transforms)
    x = {k: torch.rand(5, *v.shape[1:]) for k, v in obs.items()}
    q = avg(x)
    mirrored = avg({k: torch.flip(v, dims=(-1,)) for k, v in x.items()})
    assert not torch.allclose(net(x), q)
    assert torch.allclose(mirrored[:, [1, 0, 2]], q, atol=1e-6)               # mirror the picture, swap the actions


@pytest.mark.parametrize("declared, space, match", [
    ({9: (1, 0, 2)}, None, "transform 9 is not one of 1..7"),
    ({4: (0, 0, 2)}, None, "not a permutation"),
    ({1: (1, 0, 2)}, None, "needs square images"),                             # a quarter turn of a 6x8 frame
    ({4: (1, 0, 2)}, gym.spaces.Box(0, 1, (5,), np.float32), "needs image observations"),
])
def test_bad_symmetry_declarations_are_one_line_errors(declared, space, match):
    with pytest.raises(PixelpilotError, match=match) as err:
        declared_action_table(_Mirrored(declared, space), "agent.symmetry_augment")
    assert "\n" not in str(err.value)


def test_dihedral_mirrors_non_square_pictures_and_refuses_to_quarter_turn_them():
    x = np.arange(2 * 3 * 6 * 8, dtype=np.uint8).reshape(2, 3, 6, 8)
    np.testing.assert_array_equal(dihedral(x, np.array([4, 0])), np.stack([x[0, ..., ::-1], x[1]]))
    t = torch.from_numpy(x)
    assert torch.equal(dihedral(t, torch.tensor([0, 4])), torch.stack([t[0], torch.flip(t[1], dims=(-1,))]))
    with pytest.raises(ValueError, match="quarter turns need square images"):
        dihedral(x, np.array([1, 0]))


def _ranged_space(n=1):
    return gym.spaces.Dict({"frame": gym.spaces.Box(0, 255, (3, 6, 8), np.uint8),
                            "range": gym.spaces.Box(0.0, 5.0, (n,), np.float32)})


def test_a_declared_invariant_vector_is_kept_as_it_is_by_augment_and_average():
    """A vector the world declares unchanged by its transforms (the drone's rangefinder) passes the
    check, is left alone by augment_batch, and is repeated as it is by the group average; an
    undeclared one is still refused."""
    from pixelpilot.models import GroupAveraged

    with pytest.raises(PixelpilotError, match="needs image observations"):
        declared_action_table(_Mirrored(space=_ranged_space()), "agent.symmetry_augment")
    with pytest.raises(PixelpilotError, match="must list observation keys"):
        declared_action_table(_Mirrored(space=_ranged_space(), invariant="range"), "agent.symmetry_augment")
    table = declared_action_table(_Mirrored(space=_ranged_space(3), invariant=("range", "absent")),
                                  "agent.symmetry_augment")
    assert table.still == frozenset({"range"})
    rng = np.random.default_rng(0)
    obs = {"frame": rng.integers(0, 255, (32, 3, 6, 8), dtype=np.uint8),
           "range": rng.random((32, 3)).astype(np.float32)}       # 3 wide: a flip would reorder it
    b = Batch(obs=obs, actions=rng.integers(0, 3, 32), rewards=np.zeros(32, np.float32), next_obs=obs,
              discounts=np.ones(32, np.float32), weights=np.ones(32, np.float32), indices=np.arange(32))
    out = augment_batch(b, table.perm, np.random.default_rng(1), table.transforms, table.still)
    flipped = np.random.default_rng(1).integers(0, 2, 32).astype(bool)
    np.testing.assert_array_equal(out.obs["frame"][flipped], obs["frame"][flipped][..., ::-1])
    np.testing.assert_array_equal(out.obs["range"], obs["range"])
    assert not np.array_equal(dihedral(obs, np.full(32, 4))["range"], obs["range"])   # without still: flipped

    class Reads(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.a, self.b = torch.nn.Linear(3 * 6 * 8, 3), torch.nn.Linear(3, 3)

        def forward(self, x):
            return self.a(x["frame"].flatten(1)) + self.b(x["range"])

    torch.manual_seed(0)
    net = Reads()
    avg = GroupAveraged(net, table.perm, table.transforms, table.still)
    x = {"frame": torch.rand(5, 3, 6, 8), "range": torch.rand(5, 3)}
    q = avg(x)
    expect = (net(x) + net({"frame": torch.flip(x["frame"], dims=(-1,)), "range": x["range"]})[:, [1, 0, 2]]) / 2
    assert torch.allclose(q, expect, atol=1e-6)
    mirrored = avg({"frame": torch.flip(x["frame"], dims=(-1,)), "range": x["range"]})
    assert torch.allclose(mirrored[:, [1, 0, 2]], q, atol=1e-6)
