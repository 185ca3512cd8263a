# mocap_node: every parameter with its default (declared, with descriptions and ranges, in
# robbit_sim/sim_params.py). Noise, latency and dropouts follow docs/hardware.md
# §4.2 and §4.5 (tags [U]: tune against a real OptiTrack recording).
/**/mocap_node:
  ros__parameters:
    backend: 'sim'                        # (sim | csv) read-only
    frame_id: 'world'
    rate: 250.0                           # [Hz] [1, 2000] read-only
    latency: 0.006                        # [s] [0, 1] read-only
    stamp: 'exposure'                     # (exposure | publication) read-only
    poll_period: 0.004                    # [s] [0, 0.1] read-only
    frame_jitter: 0.0001                  # [s] [0, 0.01] read-only
    position_noise_std: 0.0002            # [m] [0, 0.1] read-only
    angle_noise_std: 0.00175              # [rad] [0, 0.5] read-only
    dropout_probability: 0.002            # [1/frame] [0, 1] read-only
    dropout_mean_length: 20.0             # [frames] [1, 10000] read-only
    single_frame_loss: 0.001              # [1/frame] [0, 1] read-only
    seed: 0                               # [0, 2147483647] read-only
    csv_path: ''                          # read-only
    rigid_body: ''                        # read-only
    up_axis: 'y_up'                       # (y_up | z_up) read-only
    length_units: ''                      # ('' | m | cm | mm) read-only
    replay_rate: 1.0                      # [1] [0.01, 100] read-only
    loop: false                           # read-only
