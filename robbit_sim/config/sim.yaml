# sim_node: every parameter with its default (declared, with descriptions and ranges, in
# robbit_sim/sim_params.py; `ros2 param describe /robbit/sim_node <name>` shows them).
# Comment: [unit] [range] or (choices); read-only ones can only be set at start-up.
# Physics (paper Table I) and device values tagged [U] in docs/hardware.md are unverified.
/**/sim_node:
  ros__parameters:
    pacing: 'realtime'                    # (realtime | max | lockstep) read-only
    realtime_factor: 1.0                  # [1] [0.01, 100]
    realtime_catchup: 1.25                # [1] [1, 4] after a stall, at most this x the clock
    realtime_max_lag: 0.1                 # [s] [0, 10] further behind: a counted slip
    lockstep_timeout: 1.0                 # [s] [0.001, 600]
    lockstep_command_delay: 4             # [periods] [0, 100]
    lockstep_resend_period: 0.05          # [s] [0.001, 10]
    autostart: true                       # read-only
    wait_for_clock_subscribers: 0         # [0, 1000] read-only
    control_period: 0.001                 # [s] [0.0001, 0.01] read-only
    clock_publish_rate: 1000.0            # [Hz] [1, 10000] read-only
    state_publish_rate: 1000.0            # [Hz] [1, 10000] read-only
    rtf_log_period: 5.0                   # [s] [0, 3600]
    physics:
      shape: 'disc'                       # read-only
      radius: 0.2                         # [m] [0.001, 10] read-only
      eccentricity: 0.1                   # [m] [0.0001, 10] read-only
      body_mass: 0.974                    # [kg] [0.001, 100] read-only
      flywheel_mass: 0.431                # [kg] [0.001, 100] read-only
      body_inertia: 0.003                 # [kg*m^2] [1e-07, 10] read-only
      flywheel_inertia: 0.0015            # [kg*m^2] [1e-07, 10] read-only
      gravity: 9.81                       # [m/s^2] [0, 100] read-only
      friction: 1.0                       # [1] [0, 10] read-only
      gear_ratio: 2.4                     # [1] [0.01, 1000] read-only
      dt: 0.0002                          # [s] [1e-06, 0.01] read-only
      mass_model: 'total'                 # (total | body) read-only
      brake_model: 'ideal'                # (ideal | servo) read-only
      servo_travel_time: 0.057            # [s] [0, 1] read-only
      brake_pins: 3                       # [1] [1, 36] read-only
    epos2:
      torque_constant: 0.0534             # [N*m/A] [0.0001, 10] read-only
      current_limit_ma: 5000.0            # [mA] [0, 50000] read-only
      current_time_constant: 0.0005       # [s] [0, 0.1] read-only
      current_slew_rate: 0.0              # [mA/s] [0, 1e+09] read-only
      max_speed_rpm: 4300.0               # [rpm] [0, 100000] read-only
      counts_per_revolution: 2000         # [counts] [1, 1048576] read-only
      velocity_window: 0.005              # [s] [0.0001, 1] read-only
      current_noise_ma: 0.0               # [mA] [0, 1000] read-only
      seed: 0                             # [0, 2147483647] read-only
    servo:
      release_pulse_us: 1500.0            # [us] [500, 2500] read-only
      engage_pulse_us: 1600.0             # [us] [500, 2500] read-only
      pulse_min_us: 1000.0                # [us] [500, 2500] read-only
      pulse_max_us: 2000.0                # [us] [500, 2500] read-only
      degrees_per_us: 0.18                # [deg/us] [0.001, 10] read-only
      speed_deg_per_s: 315.7894736842105  # [deg/s] [1, 10000] read-only
      frame_period: 0.02                  # [s] [0, 0.1] read-only
