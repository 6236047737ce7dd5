"""Every world's step() checks its action the same way: an integer of its Discrete space, else one line."""

import numpy as np
import pytest

from pixelpilot.core.actions import discrete_action, discrete_actions
from pixelpilot.core.errors import PixelpilotError


def test_an_action_in_range_is_its_int():
    assert discrete_action("X-v0", np.int64(2), 3) == 2 and discrete_action("X-v0", 0, 3) == 0
    assert discrete_action("X-v0", np.array(1), 3) == 1
    assert discrete_actions("X-v0", [0, 2, 1], 3, 3).tolist() == [0, 2, 1]


@pytest.mark.parametrize("action", [-1, 3, 1.5, "left", None])
def test_an_action_out_of_range_is_one_line(action):
    with pytest.raises(PixelpilotError, match=r"^X-v0 action .* is invalid; pass an integer in 0\.\.2$"):
        discrete_action("X-v0", action, 3)


@pytest.mark.parametrize("actions", [[0, 3], [0, -1], [0, 1, 2], [0.5, 1], ["a", "b"]])
def test_vector_actions_out_of_range_or_of_the_wrong_count_are_one_line(actions):
    with pytest.raises(PixelpilotError, match=r"^X-v0 actions .* are invalid; pass 2 integers in 0\.\.2$"):
        discrete_actions("X-v0", actions, 3, 2)


def test_the_navigation_world_refuses_a_negative_move_it_would_have_wrapped_around():
    import gymnasium as gym

    import pixelpilot.envs  # noqa: F401  (registers the worlds)

    env = gym.make("pixelpilot/Navigation-v0", size=16, grid=8)
    env.reset(seed=0)
    with pytest.raises(PixelpilotError, match="Navigation-v0 action -1 is invalid; pass an integer in 0..3"):
        env.unwrapped.step(-1)
