# Parameters of gear_dyn_sim (executable sim_node). Every float has a decimal point.
/**:
  ros__parameters:
    gear_pair: nasa_12_36          # preset name or path of a 'model: physical' file
    # backlash and damping_ratio start from the gear-pair file's values; to override:
    # backlash: 0.0005             # m, total along the line of action (2b)
    # damping_ratio: 0.05          # zeta
    real_time_factor: 1.0          # 0.0: as fast as possible
    samples_per_mesh: 32           # 1 .. 4096 per mesh period
    initial_speed_rpm: 1000.0      # pinion; negative: reverse flank
    initial_torque_nm: 537.12      # pinion
    max_speed_rate: 5000.0         # rpm per simulated second
    min_speed_rpm: 10.0
    max_speed_rpm: 60000.0
    max_torque_nm: 5000.0
    timer_period: 0.02             # s of wall time
    fast_chunk: 0.2                # s simulated per tick at real_time_factor 0.0
    publish_clock: true
    poincare_rate: 100.0           # Hz of wall time: points on ~/poincare (0.0: none)
    drive:
      topic: ''                    # sensor_msgs/JointState driving the pinion; '' for none
      joint: ''                    # joint of drive.topic (velocity rad/s, effort N m); '': first
    record:
      path: ''                     # bag to write; empty: no recording
      format: mcap                 # mcap: one .mcap file; rosbag2: a bag directory
      compression: none            # none or zstd (MCAP chunk compression)
      overwrite: false             # true: replace an existing bag at path
      flush_period: 1.0            # s of wall time between chunk flushes
