# Estimator parameter file of the worked example in doc/own-aircraft.md: only what differs
# from the packaged config/estimator.yaml (every other setting is taken from there).
aerostate_estimator:
  ros__parameters:
    model_config: my_aircraft.yaml
    fused_coefficients: [C_Z]
