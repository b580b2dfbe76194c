# Estimator parameter file of the ATTAS example in doc/own-aircraft.md ("A real flight-test
# record"): only what differs from the packaged config/estimator.yaml. The density comes from
# the record's static pressure and temperature (p/(R T)); the flow angles and airspeed are
# already at the CG (no boom correction); the accelerometer sits at the book's sensor position
# (umr_reg_attas.m), body FRD. The noise figures are assumed, not from the book.
aerostate_estimator:
  ros__parameters:
    model_config: attas.yaml
    fused_coefficients: [C_Z]
    imu_lever_arm_m: [-1.010, 0.886, 0.103]
    air_data_lever_arm_m: [0.0, 0.0, 0.0]
    vane_noise_deg: 0.1
    airspeed_noise_mps: 0.3
