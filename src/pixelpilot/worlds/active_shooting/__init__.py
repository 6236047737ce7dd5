"""Drone active shooting (paper 002): frontal close-up shots of people in a city block, issue 12.

Modules, lowest first:

* ``people``     the 14 procedural people (height, build, skin, hair, clothes; a face with eyes, nose,
                 mouth and hair at the back; a ``face_<name>`` site as ground truth), the fixed
                 10 train / 4 test split by name (paper Fig. 2).
* ``scene``      the city block MJCF (street, pavements, buildings, trees, benches, bus stop, cars)
                 and the drone (mocap camera body plus a visible quadrotor).
* ``settings``   ``ActiveShootingConfig``: the env's kwargs, validated once; the options not in the paper.
* ``kinematics`` the nine actions as velocity commands, eq. 2-3's errors, the face-in-frame test.
* ``camera``     pinhole projection, a pixel's ray, the crop around a pixel.
* ``world``      ``DroneWorld``: the compiled city, episodes (starts, steps, eq. 4's terms) and the
                 sensors (frame, face view, rangefinder, face boxes); the choices where eq. 2-3 are
                 ambiguous.
* ``env``        ``pixelpilot/ActiveShooting-v0`` (``ActiveShootingEnv``) and its natively batched
                 version (``ActiveShootingVectorEnv``, same frames): spaces, reward, ends, infos.
* ``baselines``  the stay policy (paper Table 2's baseline) and a scripted geometric controller that
                 knows the face pose (an upper bound).
* ``actuator``   each action as MAVLink's body frame sees it (for ``serve --send``).
"""
