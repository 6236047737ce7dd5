"""Sweeps on Ray Tune (``pixelpilot sweep``): a grid of config settings x seeds, every trial a normal
run folder, a table and a plot of the final metric per setting with confidence intervals over seeds.

Ray is imported only while a sweep runs (``import pixelpilot`` does not import it).
"""

from pixelpilot.sweeps.run import run_sweep
from pixelpilot.sweeps.spec import SweepOptions

__all__ = ["SweepOptions", "run_sweep"]
