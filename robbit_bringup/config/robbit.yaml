# Every parameter of every Robbit node, in one file (ros2 --params-file format).
# `ros2 run robbit_bringup stack` and `ros2 launch robbit_bringup robbit_sim.launch.py` pass it
# to every node; each node's own defaults (and ranges) are declared in its code and listed in
# its package's config/*.yaml. Nodes run in the /robbit namespace.

/robbit/recorder:
  ros__parameters:
    use_sim_time: true
    output: runs/run.mcap        # the stack overrides this with runs/<name>.mcap
    topics: [motor/torque_setpoint, motor/state, encoder, brake/command, brake/events, sim/state,
             hw/motor/command, hw/motor/feedback, hw/servo/command, gait/metrics, mocap/pose,
             /clock]
    flush_period: 0.5            # [s] wall clock; a crash loses at most this much
    compression: zstd            # zstd | lz4 | none
    run_parameters: ''           # YAML/JSON text or file path: written to the robbit record
    discovery_period: 0.2        # [s] wall clock
    queue_depth: 1000            # subscription history [messages]
    overwrite: false
    fsync: false

/robbit/gait_metrics:
  ros__parameters:
    use_sim_time: true
    window: 10.0                 # [s] sliding window of the figures
    publish_period: 1.0          # [s] sim time
    source: auto                 # auto (mocap/pose if it arrives, else sim/state) | mocap | sim
