# Arm simulator (sta arm-sim --config config/arm/arm_sim.yaml). Every key is optional;
# these are the defaults.
max_speed_m_s: 0.25
max_accel_m_s2: 1.0
max_angular_speed_deg_s: 30.0
max_angular_accel_deg_s2: 114.6
settle_time_constant_s: 0.02     # exponential settle after the velocity profile ends
settle_overshoot_m: 0.0002       # servo overshoot along the motion at the end of the profile
settle_overshoot_deg: 0.01
settle_tolerance_m: 0.000002     # moving -> idle below this residual
telemetry_rate_hz: 50.0          # advertised in the controller heartbeat
heartbeat_period_s: 0.1
heartbeat_timeout_s: 0.5         # client heartbeat silent this long: stop, fault heartbeat_lost
noise_position_m: 0.000005       # telemetry noise, 1 sigma per axis
noise_rotation_deg: 0.0005       # telemetry noise, 1 sigma per rotation-vector component
seed: 1
reach_m: 2.0                     # the controller's own limit
initial_pose:                    # home: 0.4 m ahead, 0.3 m up, tool pointing along base +x
  translation_m: [0.4, 0.0, 0.3]
  rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
