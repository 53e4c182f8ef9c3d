# Workspace limits checked by the client (CanArm) before any move is sent.
# Base frame: x ahead of the arm toward the bench targets, z up. The targets stand about
# 0.3-1.2 m ahead (the daemon's default world puts the Bit Carousel face at x = 1.2 m,
# facing the arm), and the RGA lies on the terrain below the base; the box and the cone
# admit every ICD viewpoint of targets placed there (tests/drivers/arm/workspace_test.cpp).
min_m: [-0.30, -1.00, -0.60]        # flange origin, base frame
max_m: [1.40, 1.00, 1.20]
approach_axis_base: [1.0, 0.0, 0.0] # the tool points ahead...
max_tilt_deg: 120.0                 # ...or down at the terrain, never back at the lander
max_speed_m_s: 0.25
# Volumes the flange origin never enters, checked along the straight path of every move
# (not only at its end). A zone holds the margin for the tool, the camera and the arm's links.
# The arm's own base column (to be surveyed on the bench): the far views of targets 0.6 m
# ahead bring the flange within 0.08 m of the base axis (tests/drivers/arm/workspace_test.cpp).
keep_out:
  - name: arm_base_column
    cylinder: {center_xy_m: [0.0, 0.0], radius_m: 0.05, z_min_m: -0.60, z_max_m: 0.15}
