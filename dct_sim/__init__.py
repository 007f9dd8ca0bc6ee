"""dct_sim: synchroniser engagement in a dual clutch transmission powertrain.

Data flows config/ -> dct_sim.config -> dct_sim.physics (ROS-free step functions)
-> dct_sim.cosim (monolithic master) / dct_sim.nodes (ROS 2 shells) -> bags/ -> dct_sim.analysis.
"""
__version__ = "0.1.0"
