"""Navigation world of paper 001: a DQN moves a blue agent to a green goal past red obstacles.

- :mod:`layout`: the grid, layouts (generated from seeds or parsed from dream masks) and pixels.
- :mod:`env`: ``NavigationEnv`` (OpenCV drawing, the reference) and ``NavigationVectorEnv`` (numpy
  native batch, the same frames).
- :mod:`torch_env`: ``TorchNavigationBatch``, the same world as tensors on any torch device.
"""
