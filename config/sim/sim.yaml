# Simulation configuration for sta-sim and the simulated cameras (not ICD data: the ICD does
# not say where the targets stand relative to the arm, nor how precise the arm is).
# Poses map the target frame into the arm base frame (base z up). The vertical faces stand
# in front of the arm, facing it, target +y = base +z ("up" for the sun).
world:
  bit_carousel: {rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], translation_m: [0.80, 0.00, 0.30]}
  os_container: {rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], translation_m: [0.80, 0.30, 0.30]}
  os_lid:       {rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], translation_m: [0.70, -0.30, 0.20]}
  workbench:    {rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]], translation_m: [0.70, 0.00, -0.10]}
  rga:          {rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]], translation_m: [0.70, 0.00, -0.60]}  # terrain frame
arm_positioning_error: {translation_m: 0.0005, rotation_deg: 0.05}   # 1 sigma per axis, flange frame
near_prior_error: {translation_m: 0.003, rotation_deg: 0.5}          # intermediate/close prior, 1 sigma per axis (not OS)
tag_board_prior_error: {translation_m: 0.020, rotation_deg: 3.0}  # os_lid/workbench, 1 sigma per axis: the ICD gives none;
                                                                 # the Bit Carousel's teach-point error (arm/viewpoints.yaml)
camera_seed: 20261214                                                # the simulated camera's PRNU pattern
arm_occluders:                     # shadow casters only, never seen by the camera
  enabled: true
  housing_half_m: [0.045, 0.040, 0.060]   # camera housing box, camera frame half extents
  housing_offset_z_m: -0.040              # box centre behind the camera's optical centre
  link_radius_m: 0.035                    # tool and wrist: cylinder from the flange back along -z
  link_length_m: 0.60
os_prior_error:                    # OS intermediate/close priors: error magnitudes uniform up to these
  intermediate: {translation_m: 0.013, rotation_deg: 9.7}   # 2x the published far Table 2 mean (6.501 mm, 4.861 deg)
  close: {translation_m: 0.0025, rotation_deg: 3.3}         # 2x the published intermediate mean (1.240 mm, 1.659 deg)
                                                            # (far: the ICD bound, arm/viewpoints.yaml, 15 cm / 15 deg)
held_tube:                         # the sample tube in the gripper, seen and casting shadows (os_container only)
  enabled: true
  side_material: {albedo: 0.40, specular: 0.50, roughness: 0.35}   # brushed metal; the tip is the ICD tube_cap
