# Flow-state estimator (aerostate_ros.estimation) and the `estimator` node.
# Descriptions, units, ranges: aerostate_ros/estimation/settings.py
# (`estimator --help` lists them). Angles in degrees, everything else SI.
# Keyed /** (any node): applies under any namespace (-r __ns:=/ac1) and node name.
/**:
  ros__parameters:
    model_config: generic_fighter.yaml
    filter: ekf
    fused_coefficients: [C_Z, C_l]
    # flow-state process noise and initial uncertainty
    x_process_noise: 0.00001
    x_target_noise_deg: 1.0
    x_rate_noise: 0.5
    C_l_vor_process_noise: 0.0001
    x_initial_std: 0.002
    C_l_vor_initial_std: 0.01
    # model and input error of the coefficient measurements
    C_Z_model_std: 0.02
    C_m_model_std: 0.005
    C_l_model_std: 0.001
    # measurement biases (random walks)
    C_Z_bias_std: 0.01
    C_Z_bias_random_walk: 0.001
    C_m_bias_std: 0.005
    C_m_bias_random_walk: 0.0005
    C_l_bias_std: 0.001
    C_l_bias_random_walk: 0.0001
    # static envelope tables: their relative uncertainty, corrections learned in flight
    table_corrections: learn
    table_correction_spacing_deg: 10.0
    C_Z1_table_std: 0.1
    C_Z2_table_std: 0.1
    C_m1_table_std: 0.1
    C_m2_table_std: 0.1
    table_correction_random_walk: 0.05
    # buffet: measurement noise estimated from the innovations (0: off)
    buffet_time_constant_s: 0.5
    buffet_correlation_s: 0.05
    # online identification of tau1, tau2 (0: off)
    tau_online_std: 0.0
    tau_online_random_walk: 0.0
    # post-flight RTS smoother: its filter pass's x process noise, times the above
    smoother_process_noise_scale: 0.1
    # the instruments (doc/inputs.md): topics, mounting, expected rates, noise (data sheet)
    imu_topic: imu
    air_data_topic: air_data
    dynamic_pressure_topic: air_data/dynamic_pressure
    controls_topic: control_surfaces
    thrust_topic: thrust
    static_pressure_topic: air_data/static_pressure
    temperature_topic: air_data/temperature
    imu_frame_id: imu_link
    imu_rotation_rpy_deg: [180.0, 0.0, 0.0]
    imu_lever_arm_m: [0.0, 0.0, 0.0]
    air_data_frame_id: air_data_link
    air_data_rotation_rpy_deg: [180.0, 0.0, 0.0]
    air_data_lever_arm_m: [7.5, 0.0, 0.0]
    elevator_joint: elevator
    aileron_joint: aileron
    rudder_joint: rudder
    accel_noise_mps2: 0.014
    gyro_noise_deg_s: 0.07
    vane_noise_deg: 0.15
    airspeed_noise_mps: 0.6
    # air-data tracker and angular-acceleration fit
    specific_force_process_noise_mps2: 0.0035355
    gravity_random_walk_mps2: 0.02
    angular_accel_window_s: 0.1
    angular_accel_order: 2
    density_kgpm3: 1.225
    density_time_constant_s: 0.1
    # gating, ordering, staleness, alerts
    angular_accel_std_radps2: 50.0
    jerk_std_mps3: 500.0
    surface_rate_std_deg_s: 60.0
    gate: 5.0
    rejection_timeout_s: 0.5
    reorder_window_s: 0.02
    air_data_timeout_s: 0.1
    dynamic_pressure_timeout_s: 0.1
    static_pressure_timeout_s: 1.0
    temperature_timeout_s: 5.0
    imu_timeout_s: 0.05
    controls_timeout_s: 0.2
    thrust_timeout_s: 0.2
    # robustness (README "Robustness"): time line, low airspeed, model range, instrument ranges
    max_stamp_jump_s: 0.2
    min_dynamic_pressure_pa: 100.0
    beta_limit_deg: 30.0
    gyro_range_deg_s: 2000.0
    accel_range_mps2: 160.0
    airspeed_range_mps: 400.0
    margin_warn: 0.5
    margin_error: 0.2
