import gymnasium as gym
import numpy as np
import pytest
import torch

from pixelpilot.core.errors import PixelpilotError
from pixelpilot.worlds.navigation.env import NavigationEnv, NavigationVectorEnv, layout_seed
from pixelpilot.worlds.navigation.layout import (Layout, WorldSpec, cells_mask, connected, frame_chw,
                                               generate_layout, goal_distances, layout_from_masks)
from pixelpilot.worlds.navigation.torch_env import TorchNavigationBatch

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def hand_layout(spec: WorldSpec, blocked_cells, start, goal) -> Layout:
    blocked = np.zeros((spec.grid, spec.grid), dtype=bool)
    for r, c in blocked_cells:
        blocked[r, c] = True
    return Layout(blocked=blocked, goal=goal, start=start, obstacle_mask=cells_mask(blocked, spec),
                  rects=[(r, c, r, c) for r, c in blocked_cells])


def make(**kw):
    return NavigationEnv(size=24, grid=6, max_steps=kw.pop("max_steps", 20), **kw)


def test_moves_cost_one_and_walls_block():
    env = make()
    lay = hand_layout(env.s.spec, [(3, 3)], start=(0, 0), goal=(5, 5))
    env.reset(seed=0, options={"layout": lay})
    obs, r, term, trunc, info = env.step(UP)          # off the top edge: blocked, stays
    assert (r, term, trunc, info["agent"]) == (-1.0, False, False, (0, 0))
    obs, r, term, trunc, info = env.step(RIGHT)
    assert (r, term, info["agent"], info["collision"], info["is_success"]) == (-1.0, False, (0, 1), False, False)


def test_collision_ends_with_minus_300():
    env = make()
    lay = hand_layout(env.s.spec, [(0, 1)], start=(0, 0), goal=(5, 5))
    env.reset(seed=0, options={"layout": lay})
    _, r, term, trunc, info = env.step(RIGHT)
    assert (r, term, trunc, info["collision"]) == (-300.0, True, False, True)


def test_goal_ends_with_plus_25_and_optimal_return():
    env = make()
    lay = hand_layout(env.s.spec, [], start=(0, 0), goal=(0, 3))
    env.reset(seed=0, options={"layout": lay})
    rewards = [env.step(RIGHT)[1] for _ in range(2)]
    _, r, term, _, info = env.step(RIGHT)
    assert rewards == [-1.0, -1.0] and r == 25.0 and term and info["is_success"]
    assert sum(rewards) + r == 25 - (3 - 1)   # the paper's +19 is a 7-move path


def test_step_limit_truncates_and_wall_collide_option():
    env = make(max_steps=3)
    lay = hand_layout(env.s.spec, [], start=(0, 0), goal=(5, 5))
    env.reset(seed=0, options={"layout": lay})
    outs = [env.step(UP) for _ in range(3)]
    assert [o[3] for o in outs] == [False, False, True] and not any(o[2] for o in outs)
    env = make(wall="collide")
    env.reset(seed=0, options={"layout": lay})
    _, r, term, _, info = env.step(UP)
    assert r == -300.0 and term and info["collision"]


def test_eight_actions_move_diagonally():
    env = make(actions=8)
    assert env.action_space.n == 8
    lay = hand_layout(env.s.spec, [], start=(2, 2), goal=(5, 5))
    env.reset(seed=0, options={"layout": lay})
    assert env.step(7)[4]["agent"] == (3, 3)   # down-right
    assert env.step(4)[4]["agent"] == (2, 2)   # up-left


def test_generated_layouts_are_playable_and_splits_disjoint():
    spec = WorldSpec(size=24, grid=12)
    for seed in range(200):
        lay = generate_layout(seed, spec)
        assert not lay.blocked[lay.start] and not lay.blocked[lay.goal]
        assert connected(lay.blocked, lay.start, lay.goal)
        assert abs(lay.start[0] - lay.goal[0]) + abs(lay.start[1] - lay.goal[1]) >= spec.min_goal_distance
        assert (cells_mask(lay.blocked, spec) == lay.obstacle_mask).all()
    rng = np.random.default_rng(0)
    seeds = {s: {layout_seed(rng, s, None) for _ in range(500)} for s in ("train", "val", "test")}
    assert not (seeds["train"] & seeds["val"]) and not (seeds["train"] & seeds["test"]) and not (seeds["val"] & seeds["test"])


def _random_actions(n_envs, steps, n_actions=4, seed=0):
    return np.random.default_rng(seed).integers(0, n_actions, size=(steps, n_envs))


@pytest.mark.parametrize("size,grid", [(84, 12), (24, 12), (31, 6)])
def test_opencv_numpy_and_torch_frames_are_equal(size, grid):
    n, kw = 4, {"size": size, "grid": grid, "max_steps": 12}
    sync = gym.vector.SyncVectorEnv([lambda: NavigationEnv(**kw) for _ in range(n)])
    native = NavigationVectorEnv(num_envs=n, **kw)
    tb = TorchNavigationBatch(n, device="cpu", **kw)
    a, _ = sync.reset(seed=5)
    b, _ = native.reset(seed=5)
    c = tb.reset(seed=5)[0].numpy()
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(a, c)
    resets = 0
    for t, act in enumerate(_random_actions(n, 60)):
        xa, ra, ta, ua, _ = sync.step(act)
        xb, rb, tb_, ub, _ = native.step(act)
        xc, rc, tc, uc, _ = tb.step(torch.as_tensor(act))
        np.testing.assert_array_equal(xa, xb, err_msg=f"numpy frame, step {t}")
        np.testing.assert_array_equal(xa, xc.numpy(), err_msg=f"torch frame, step {t}")
        np.testing.assert_array_equal(ra, rb)
        np.testing.assert_array_equal(ra, rc.numpy())
        np.testing.assert_array_equal(ta | ua, (tb_ | ub))
        np.testing.assert_array_equal(ta | ua, (tc | uc).numpy())
        resets += int((ta | ua).sum())
    assert resets > 0  # the episodes ended and restarted during the comparison


def test_frames_show_the_state():
    spec = WorldSpec(size=84, grid=12)
    lay = generate_layout(1, spec)
    env = NavigationEnv(size=84, grid=12)
    obs, info = env.reset(seed=0, options={"layout": lay})
    np.testing.assert_array_equal(obs, frame_chw(lay, spec))
    red = (obs[0] == 255) & (obs[1] == 0) & (obs[2] == 0)
    assert (red == (lay.obstacle_mask)).all()
    blue = (obs[2] == 255) & (obs[0] == 0)
    y0, x0, y1, x1 = spec.cell_box(*lay.start, spec.inset)
    assert blue.sum() == (y1 - y0 + 1) * (x1 - x0 + 1) and blue[y0:y1 + 1, x0:x1 + 1].all()


def test_dream_layouts_run_the_same_in_every_env():
    spec = WorldSpec(size=24, grid=6)
    mask = np.zeros((24, 24), dtype=bool)
    yy, xx = np.mgrid[:24, :24]
    mask[(yy - 12) ** 2 + (xx - 12) ** 2 < 20] = True        # a round blob: not a rectangle
    lay = layout_from_masks(mask, start=(0, 0), goal=(5, 5), spec=spec)
    assert lay.blocked[2:4, 2:4].all() and not lay.blocked[0, 0]
    kw = {"size": 24, "grid": 6, "max_steps": 10, "layouts": [lay]}
    sync = gym.vector.SyncVectorEnv([lambda: NavigationEnv(**kw) for _ in range(2)])
    native = NavigationVectorEnv(num_envs=2, **kw)
    np.testing.assert_array_equal(sync.reset(seed=1)[0], native.reset(seed=1)[0])
    for act in _random_actions(2, 30):
        x, y = sync.step(act), native.step(act)
        for i in range(4):
            np.testing.assert_array_equal(x[i], y[i])


def test_shaping_is_potential_based_and_unshaped_reward_is_table1():
    gamma = 0.9
    env = make(shaping=1.0, shaping_gamma=gamma)
    plain = make()
    lay = hand_layout(env.s.spec, [(1, 1), (1, 2)], start=(0, 0), goal=(3, 3))
    env.reset(seed=0, options={"layout": lay})
    plain.reset(seed=0, options={"layout": lay})
    dist = goal_distances(lay.blocked, lay.goal, env.s.moves)
    disc_f, t = 0.0, 0
    for a in [DOWN, DOWN, RIGHT, LEFT, RIGHT, RIGHT, RIGHT, DOWN]:
        _, r, term, _, info = env.step(a)
        _, r0, term0, _, _ = plain.step(a)
        assert info["unshaped_reward"] == r0 and term == term0
        disc_f += gamma ** t * (r - r0)
        t += 1
        if term:
            break
    assert term and info["is_success"]
    # sum_t gamma^t F_t telescopes to gamma^T phi(s_T) - phi(s_0) = 0 - (-d(s_0))
    assert disc_f == pytest.approx(float(dist[lay.start]))


def test_value_potential_makes_optimal_moves_worth_zero():
    env = make(shaping=1.0, shaping_gamma=0.9, shaping_potential="value")
    lay = hand_layout(env.s.spec, [(2, 0), (2, 1)], start=(0, 0), goal=(4, 0))
    env.reset(seed=0, options={"layout": lay})
    path = [RIGHT, RIGHT, DOWN, DOWN, DOWN, DOWN, LEFT, LEFT]     # around the wall, the shortest path
    shaped = [env.step(a)[1] for a in path]
    assert shaped == pytest.approx([0.0] * len(path), abs=1e-9)
    env.reset(seed=0, options={"layout": lay})
    _, r_away, *_ = env.step(UP)                                 # into the edge: stays, costs more than 0
    assert r_away < -1.0
    with pytest.raises(PixelpilotError, match="Navigation-v0 argument shaping_potential='magic' is invalid; "
                                              "pass 'distance' or 'value'"):
        make(shaping=1.0, shaping_potential="magic")


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"sise": 24}, "Navigation-v0 has no argument 'sise'; did you mean 'size'?"),
    ({"zzz": 24}, "Navigation-v0 has no argument 'zzz'; remove it or use one of: actions, collision_reward, "),
    ({"actions": 6}, "Navigation-v0 argument actions=6 is invalid; pass 4 or 8"),
    ({"wall": "bounce"}, "Navigation-v0 argument wall='bounce' is invalid; pass 'block' or 'collide'"),
    ({"max_steps": 0}, "Navigation-v0 argument max_steps=0 is invalid; pass an integer >= 1"),
    ({"grid": 2, "min_goal_distance": 1}, "Navigation-v0 arguments: grid must be >= 3 cells, got 2; fix that argument"),
    ({"layouts": []}, "Navigation-v0 argument layouts=() is invalid; pass at least one Layout"),
])
def test_bad_kwargs_are_one_line_naming_the_argument(kwargs, message):
    for build in (NavigationEnv, lambda **kw: NavigationVectorEnv(num_envs=2, **kw)):
        with pytest.raises(PixelpilotError) as err:
            build(**kwargs)
        assert str(err.value).startswith(message) and "\n" not in str(err.value)
