"""dct_sim: synchroniser engagement in a dual clutch transmission powertrain.

Data flows config/ -> dct_sim.config -> dct_sim.physics (ROS-free step functions)
-> dct_sim.cosim (monolithic master) / dct_sim.nodes (ROS 2 shells) -> bags/ -> dct_sim.analysis.
"""
import os as _os

# The matrices here are small (at most 30 x 45): BLAS worker threads only cost time, and spin on
# the cores the other simulation processes need. Applies when dct_sim is imported before numpy.
_os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

__version__ = "0.1.0"
