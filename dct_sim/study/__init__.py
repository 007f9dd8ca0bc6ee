"""Parameter studies on the monolithic reference (ROS-free).

``definition``: a study (command-line ``KEY=SPEC`` strings and/or a YAML study file) -> a
validated :class:`~dct_sim.study.definition.Study` -> its list of points.
``point``: one point -> one flat row (parameters, summary figures, error text).
``output``: the resumable output directory (rows.jsonl, CSV, Parquet, plots).
The command line (``dct_sim.sweep``) only wires these together with an executor.
"""
