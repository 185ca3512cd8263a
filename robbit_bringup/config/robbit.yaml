# Every parameter of every Robbit node, in one file (ros2 --params-file format).
# `ros2 run robbit_bringup stack` and `ros2 launch robbit_bringup robbit_sim.launch.py` pass it
# to every node; each node's own defaults (and ranges) are declared in its code and listed in
# its package's config/*.yaml. Nodes run in the /robbit namespace.
