# brake_trigger defaults (every value as declared in robbit_control/brake_trigger.py).
# Paper Section V: T = 0.16 N*m, brake at omega_rel = 58 rad/s -> dzeta_lim = 1e-3 * 58.
/robbit/brake_trigger:
  ros__parameters:
    use_sim_time: true
    executor: events              # events (rclpy C++ EventsExecutor) | single_threaded (read-only)
    torque: 0.16                  # charging torque T [N*m] (side: torque_reference)
    impulse_limit: 0.058          # dzeta_lim [N*m*s]
    hold_time: 0.1                # torque-off time after a brake [s]
    release_delay: 0.08           # brake command -> release [s], <= hold_time, > servo close time (57 ms + 20 ms frame)
    inertia_body: 0.003           # I_S [kg*m^2]
    inertia_flywheel: 0.0015      # I_R [kg*m^2]
    torque_reference: motor       # motor (x gear_ratio at the flywheel) | flywheel
    gear_ratio: 2.4               # used with torque_reference motor (read-only)
    max_relative_speed: 187.0     # [rad/s]; impulse limits needing more are rejected
    trigger: compensated          # compensated | plain (the paper's trigger) (read-only)
    servo_travel_time: 0.057      # compensated: plate travel release -> engage [s]
    servo_frame_period: 0.02      # compensated: servo frame [s] (0: new width at once)
    servo_latency: 0.002          # compensated: brake command sample -> servo [s]
    encoder_delay: 0.0025         # compensated: encoder speed lag [s]
    torque_delay: 0.0025          # compensated: setpoint sample -> torque at the flywheel [s]
    ramp_window: 0.015            # compensated: ramp fit time constant [s]
    servo_engage_us: 1600         # servo pulse, brake engaged [us]
    servo_release_us: 1500        # servo pulse, brake released [us]
    servo_link: topic             # topic: hw/servo/command (sim node) (read-only)
    encoder_timeout: 0.05         # stale encoder after this long [s]
    stale_brake: release          # brake while stale: release | engage
    setpoint_heartbeat: 0.02      # setpoint on change and at least this often [s]; 0: every sample
    enabled: true                 # cycle runs from start-up (~/enable toggles it)
