"""Mobile-robot world of paper 003 (detector-guided robot: Faster R-CNN front end + Double DQN), issue 14.

Built on the road world (:mod:`pixelpilot.worlds.driving`): its roads, scene, IDM / MOBIL traffic (the
other robots), pedestrians and segmentation render. Modules, lowest first:

* ``motion``  the five actions and speed rules (30-80 km/h, +-5 km/h, IDM gap keeping), pure functions.
* ``rig``     the camera rig (any width x height), YUV frames, boxes from the segmentation render.
* ``world``   ``RobotWorld``: scenarios per seed (hard braking ahead, cut-ins), the stop rule and the
              braking / stopping measurements.
* ``env``     ``pixelpilot/Robot-v0``.
"""
