"""Autonomous illumination for vehicle documentation (paper 000, Leontaris et al.), issue 3.

Modules:

* ``studio``    MuJoCo studio: procedural vehicles under a side and a top lamp; renders the
                20 x 20 DALI level grid x 3 captures to PNGs + manifest.csv, cached by scene hash.
* ``dataset``   manifest.csv loading and validation (rendered or captured on a real rig), the 2:1
                train/test split per setting.
* ``quality``   paper eq. 1-5: entropy, L* >= 230 luminance, user-feedback Gaussian, q, reward.
* ``env``       ``pixelpilot/Illumination-v0`` and its natively batched version.
* ``baselines`` random, no action, mean-L* feedback controller, zone-knowing oracle.
* ``protocol``  paper section IV evaluation (2000 iterations, abrupt changes) and the metrics.
* ``report``    paper Fig. 1b, 2, 6, 7, 9 and the metrics table.

Choices where the paper is silent (all configurable in the task config):

* combined level of a setting = mean of the two lamps' DALI levels (0-254, the scale of mu = 205.3);
* the Gaussian weight is scaled to peak 1 (the raw pdf peaks at 0.0197), entropy is divided by 8 bits;
* c is calibrated on the training vehicles' training images so that each of them has at least
  ``zone_fraction`` (20 %) of its images in the zone (one c for all vehicles);
* lamps dim linearly with the DALI level (the standard logarithmic curve is an option);
* an abrupt change jumps to a setting in the top or bottom 5 % of the 400 sorted settings;
* an action moves 25 settings (from the darkest settings to the zone in about 12 steps, the paper's
  "approximately 10 transitions").

Departures from the paper in the default config (configs/illumination.yaml; the paper config keeps
eq. 5 as is): a small cost per increase/decrease (0.05) and a training reward on a stricter zone (the
15 % best training images instead of 20 %), so the agent stops inside the zone rather than dithering or
stopping on its edge, where a new capture's noise can drop q below 0. Evaluation always uses q >= 0.
"""
