# motor_driver defaults (every value as declared in robbit_control/motor_driver.py).
# Torques are motor side (torque_reference: motor, docs/fidelity.md); times are sim time.
/robbit/motor_driver:
  ros__parameters:
    use_sim_time: true
    executor: events              # events (rclpy C++ EventsExecutor) | single_threaded (read-only)
    transport: topic              # topic: hw/motor/command + hw/motor/feedback (sim node)
    gear_ratio: 2.4               # motor turns per flywheel turn (read-only)
    torque_constant: 0.0534       # k_T [N*m/A], EC 60 flat 100 W, motor side (read-only)
    counts_per_revolution: 2000   # encoder counts per motor revolution (read-only)
    motor_direction: 1            # +1 / -1 (read-only)
    torque_reference: motor       # side of the gear torque_limit is given on (motor | flywheel)
    torque_limit: 0.5             # |T| bound [N*m]
    current_limit: 5.0            # |i| bound [A], motor side (EPOS2 24/5)
    watchdog_timeout: 0.05        # no setpoint for this long -> zero current [s]
    command_heartbeat: 0.02       # current on change and at least this often [s]; 0: every setpoint
    state_rate: 100.0             # motor/state rate [Hz] (read-only)
