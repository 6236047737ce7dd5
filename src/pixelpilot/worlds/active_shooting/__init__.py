"""Drone active shooting (paper 002): frontal close-up shots of people in a city block, issue 12.

Modules:

* ``people``    the 14 procedural people (height, build, skin, hair, clothes; a face with eyes, nose,
                mouth and hair at the back; a ``face_<name>`` site as ground truth), the fixed
                10 train / 4 test split by name (paper Fig. 2).
* ``scene``     the city block MJCF (street, pavements, buildings, trees, benches, bus stop, cars)
                and the drone (mocap camera body plus a visible quadrotor).
* ``env``       ``pixelpilot/ActiveShooting-v0`` (``ActiveShootingEnv``) and its natively batched
                version (``ActiveShootingVectorEnv``, same frames); the reward of eq. 4 and the
                choices made where eq. 2-3 are ambiguous are documented there.
* ``baselines`` the stay policy (paper Table 2's baseline) and a scripted geometric controller that
                knows the face pose (an upper bound).
"""
