# Every parameter of every Robbit node, in one file (ros2 --params-file format).
# `ros2 run robbit_bringup stack` and `ros2 launch robbit_bringup robbit_sim.launch.py` pass it
# to every node; each node's own defaults (and ranges) are declared in its code and listed in
# its package's config/*.yaml. Nodes run in the /robbit namespace. Torques are motor-side
# (torque_reference: motor, the reading docs/fidelity.md chose from the paper's evidence).
# The robot's constants (inertias, gear ratio, motor and encoder, servo pulse widths) are not
# restated for the drivers: their defaults are robbit_common.robot, the sim's too. sim_node's
# physics/epos2/servo block stays (the recorder writes this file into the bag as the run's
# parameters, and the analysis reads the robot from it); a test checks it equals the defaults.

/robbit/recorder:
  ros__parameters:
    use_sim_time: true
    output: runs/run.mcap        # the stack overrides this with runs/<name>.mcap
    topics: [motor/torque_setpoint, motor/state, encoder, brake/command, brake/events, sim/state,
             sim/paused, hw/motor/command, hw/motor/feedback, hw/servo/command, gait/metrics,
             mocap/pose, /clock]
    flush_period: 0.5            # [s] wall clock; a crash loses at most this much
    compression: zstd            # zstd | lz4 | none
    run_parameters: ''           # YAML/JSON text or file path: written to the robbit record
    discovery_period: 0.2        # [s] wall clock
    queue_depth: 10000           # subscription history [messages]
    poll_period: 0.01            # [s] wall clock: queued messages are taken this often
    overwrite: false
    fsync: false
    # rosbag2's record options (docs/analysis.md; robbit-stack --max-bag-duration S, ...)
    max_bag_size: 0              # [bytes] split files at this size; 0: no limit
    max_bag_duration: 0.0        # [s] split files this long; 0: no limit (then one .mcap file)
    snapshot_mode: false         # keep the last messages in memory, write them on ~/snapshot
    max_cache_size: 104857600    # [bytes] snapshot cache
    max_cache_duration: 0.0      # [s] snapshot window; 0: by size only
    start_paused: false          # ~/resume starts writing
    regex: ''                    # also record topics matching this
    exclude_regex: ''            # never record topics matching this
    exclude_topics: ['']         # never record these

/robbit/gait_metrics:
  ros__parameters:
    use_sim_time: true
    window: 10.0                 # [s] sliding window of the figures
    publish_period: 1.0          # [s] sim time
    latency: 0.1                 # [s] the window ends this long before now
    source: auto                 # auto (mocap/pose if it arrives, else sim/state) | mocap | sim
    poll_period: 0.05            # [s] wall clock: sim/state, mocap/pose, brakes taken this often
    history_depth: 1000          # subscription history [messages]: 1 s of 1 kHz states

# sim_node and mocap_node: every parameter (descriptions: robbit_sim/config/*.yaml,
# `ros2 param describe`); the stack sets pacing and realtime_factor from its flags.
/robbit/sim_node:
  ros__parameters:
    use_sim_time: false                   # the sim is the /clock
    pacing: 'realtime'                    # (realtime | max | lockstep) read-only
    realtime_factor: 1.0                  # [1] [0.01, 100]
    realtime_catchup: 1.25                # [1] [1, 4] after a stall, at most this x the clock
    realtime_max_lag: 0.1                 # [s] [0, 10] further behind: a counted slip
    lockstep_timeout: 1.0                 # [s] [0.001, 600]
    lockstep_command_delay: 4             # [periods] [0, 100] read-only
    lockstep_resend_period: 0.05          # [s] [0.001, 10]
    autostart: true
    wait_for_clock_subscribers: 0         # [0, 1000] hold t = 0 until /clock has this many
    control_period: 0.001                 # [s] [0.0001, 0.01]
    clock_publish_rate: 100.0             # [Hz] [1, 10000]; nodes stamp with the samples' own
                                          # times, /clock only drives timers and watchdogs
    state_publish_rate: 250.0             # [Hz] [1, 10000]; ground truth at the camera rate
                                          # (4 readers at 1 kHz cost ~0.3 core on 2 cores)
    rtf_log_period: 5.0                   # [s] [0, 3600]
    physics:
      radius: 0.2                         # [m] [0.001, 10]
      eccentricity: 0.1                   # [m] [0.0001, 10]
      body_mass: 0.974                    # [kg] [0.001, 100]
      flywheel_mass: 0.431                # [kg] [0.001, 100]
      body_inertia: 0.003                 # [kg*m^2] [1e-07, 10]
      flywheel_inertia: 0.0015            # [kg*m^2] [1e-07, 10]
      gravity: 9.81                       # [m/s^2] [0, 100]
      friction: 1.0                       # [1] [0, 10]
      gear_ratio: 2.4                     # [1] [0.01, 1000]
      dt: 0.0002                          # [s] [1e-06, 0.01]
      mass_model: 'total'                 # (total | body)
      brake_model: 'ideal'                # (ideal | servo)
      servo_travel_time: 0.057            # [s] [0, 1]
      brake_pins: 3                       # [1] [1, 36]
    epos2:
      torque_constant: 0.0534             # [N*m/A] [0.0001, 10]
      current_limit_ma: 5000.0            # [mA] [0, 50000]
      current_time_constant: 0.0005       # [s] [0, 0.1]
      current_slew_rate: 0.0              # [mA/s] [0, 1e+09]
      max_speed_rpm: 4300.0               # [rpm] [0, 100000]
      counts_per_revolution: 2000         # [counts] [1, 1048576]
      velocity_window: 0.005              # [s] [0.0001, 1]
      current_noise_ma: 0.0               # [mA] [0, 1000]
      seed: 0                             # [0, 2147483647]
    servo:
      release_pulse_us: 1500.0            # [us] [500, 2500]
      engage_pulse_us: 1600.0             # [us] [500, 2500]
      pulse_min_us: 1000.0                # [us] [500, 2500]
      pulse_max_us: 2000.0                # [us] [500, 2500]
      degrees_per_us: 0.18                # [deg/us] [0.001, 10]
      speed_deg_per_s: 315.7894736842105  # [deg/s] [1, 10000]
      frame_period: 0.02                  # [s] [0, 0.1]

/robbit/mocap_node:
  ros__parameters:
    use_sim_time: true                    # stamps come from sim/state (backend sim)
    backend: 'sim'                        # (sim | csv)
    frame_id: 'world'
    rate: 250.0                           # [Hz] [1, 2000]
    latency: 0.006                        # [s] [0, 1]
    stamp: 'exposure'                     # (exposure | publication) pose stamps
    poll_period: 0.004                    # [s] [0, 0.1] wall time between sim/state takes
    frame_jitter: 0.0001                  # [s] [0, 0.01]
    position_noise_std: 0.0002            # [m] [0, 0.1]
    angle_noise_std: 0.00175              # [rad] [0, 0.5]
    dropout_probability: 0.002            # [1/frame] [0, 1]
    dropout_mean_length: 20.0             # [frames] [1, 10000]
    single_frame_loss: 0.001              # [1/frame] [0, 1]
    seed: 0                               # [0, 2147483647]
    csv_path: ''
    rigid_body: ''
    up_axis: 'y_up'                       # (y_up | z_up)
    length_units: ''                      # ('' | m | cm | mm)
    replay_rate: 1.0                      # [1] [0.01, 100]
    loop: false

# motor_driver and brake_trigger (descriptions and ranges: robbit_control/config/*.yaml,
# docs/control.md). Torques flywheel side; times sim time.
/robbit/motor_driver:
  ros__parameters:
    use_sim_time: true
    executor: events              # events (rclpy C++ EventsExecutor) | single_threaded
    transport: topic              # topic: hw/motor/command + hw/motor/feedback | epos2 (serial)
    # transport epos2 only (docs/hardware.md; the stack's --hardware emulated sets the port):
    port: /dev/ttyUSB0            # EPOS2 serial port (prefer /dev/serial/by-id/...)
    baud: 115200                  # [bit/s] RS232 115200; usb_v2 1000000
    node_id: 1
    framing: rs232_v1             # rs232_v1 | usb_v2
    poll_rate: 1000.0             # [Hz] wall, upper bound on EPOS2 cycles/s (0: link-limited)
    timeout: 0.5                  # [s] per byte / frame wait (maxon default)
    retries: 3                    # extra tries per transaction
    resync_delay: 0.5             # [s] after a timeout, > EPOS2 frame timeout 0x2005
    recovery_period: 1.0          # [s] wall, bring-up retry after a link/device error
    motor_direction: 1            # +1 | -1
    torque_reference: motor       # motor | flywheel (side of torque_limit; docs/fidelity.md)
    torque_limit: 0.5             # [N*m]
    current_limit: 5.0            # [A]
    watchdog_timeout: 0.05        # [s]
    command_heartbeat: 0.02       # [s] current sent on change and at least this often (0: always)
    state_rate: 100.0             # [Hz]

/robbit/brake_trigger:
  ros__parameters:
    use_sim_time: true
    executor: events              # events | single_threaded
    torque: 0.16                  # T [N*m] (side: torque_reference)
    impulse_limit: 0.059          # dzeta_lim [N*m*s] (paper Fig 11; 59 rad/s with the default inertias)
    hold_time: 0.1                # [s]
    release_delay: 0.08           # [s], <= hold_time, > servo close time
    torque_reference: motor       # motor (T at the motor, x2.4 at the flywheel) | flywheel
    max_relative_speed: 187.0     # [rad/s]
    trigger: compensated          # compensated (brake ahead, impulse at the lock = limit) | plain
    # trigger compensated only (docs/control.md, "Compensated trigger"):
    servo_travel_time: 0.057      # [s] plate travel = sim servo 100 us * 0.18 deg/us / 315.8 deg/s
    servo_latency: 0.002          # [s] brake command sample -> servo (realtime ~1-2 ms; lockstep
                                  # lockstep_command_delay periods, 4 ms: a few ms off is harmless)
    encoder_delay: 0.0025         # [s] half the sim epos2.velocity_window
    torque_delay: 0.0025          # [s] setpoint sample -> torque (transport + 0.5 ms current loop)
    ramp_window: 0.015            # [s] least-squares ramp of omega_rel
    servo_link: topic             # topic: hw/servo/command | serial (Arduino line protocol)
    # servo_link serial only (docs/hardware.md; --hardware emulated sets the port):
    servo_port: /dev/ttyACM0      # Arduino serial port (prefer /dev/serial/by-id/...)
    servo_baud: 115200            # [bit/s]
    servo_reply_timeout: 0.1      # [s] wall, per command try
    servo_retries: 2              # extra tries per command
    servo_ready_timeout: 3.0      # [s] wall, READY after the open-reset
    servo_reopen_period: 1.0      # [s] wall, reopen after a port/command error
    encoder_timeout: 0.05         # [s] = motor_driver watchdog_timeout
    stale_brake: release          # release | engage
    setpoint_heartbeat: 0.02      # [s] setpoint sent on change and at least this often (0: every
                                  # sample); < motor_driver watchdog_timeout. Lockstep sets 0.
    enabled: true
