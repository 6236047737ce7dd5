"""Road world of paper 004 (Aikins, Jagtap and Gao: DQN driving in CARLA, resilience to attacks), issue 13.

CARLA does not run here; this is a procedural MuJoCo town with the paper's sensors, actions and reward.

Modules, lowest first:

* ``roads``     seeded road generator: straights and arcs (heading bounded, so no self-crossing), lanes
                both ways, parking strips, kerbs, pavements, side-street junctions, zebra crossings,
                buildings, trees, poles and parked cars, in road coordinates (s along, d to the left).
* ``vehicle``   Table I's six actions and the ego's kinematic bicycle model (throttle, brake, steer).
* ``traffic``   pure numpy IDM / MOBIL functions, ``Traffic`` (cars on a ring of lanes, all at once) and
                ``Pedestrians`` (wait, check the road is clear, cross); reusable by any world with lanes.
* ``scene``     MJCF of a road: flat meshes for the road and its paint, boxes and cylinders for props,
                mocap bodies for traffic and pedestrians, the ego on slide/hinge joints with front,
                side and chase cameras, LiDAR and radar sites. CPU-friendly render settings.
* ``sensors``   CARLA 0.9.13 semantic palette, a segmentation camera (one GL context per process
                shared by every scene), ``mj_multiRay`` LiDAR and its bird's-eye image, proximity lines.
* ``world``     ``RoadWorld``: one compiled road; ``frame()`` advances 1/20 s, ``sense()`` renders.
* ``env``       ``pixelpilot/Driving-v0``: three frames per step, Dict(lidar, camera) or flat 12
                channels, the paper's reward terms in ``info``, declared metrics.
* ``baselines`` a ground-truth lane keeper (upper reference) and a random policy.

Choices where the paper is silent are listed in ``env``'s docstring (reward terms) and in ``vehicle``
(dynamics). The mobile-robot scenario (paper 003: front cameras, five speed/steer actions, robots
cutting in) can reuse ``roads``, ``traffic``, ``sensors`` and ``RoadWorld`` with the ego's
``front_left``/``front_right`` cameras and its own action table.
"""
