# sta-egsed on simulated hardware for the OS lid pick-and-place (issue 14): as sim-os.yaml, with
# the lid as the one target the simulated camera renders (tag36h11, four 30 mm tags) and a
# placement that sets it down on the OS container, whose pose the daemon is given (as surveyed:
# here the simulated world's own). sequences/os_lid_placement.yaml runs against it.
# Paths are relative to this file.
server_id: egsed-sim-lid
icd_dir: ../icd
dds:
  domain: 0
  config: ../dds/loopback.xml
archive_dir: ../../out/archive
camera:
  backend: sim                 # sim | aravis:<address> | v4l2:/dev/videoN
  model: ../icd/camera/sta_reference_camera.yaml
  sim_scale: 1.0               # the full 2448x2048 sensor
  sim_real_time: false         # frames as fast as they render
  render_threads: 2
arm:
  backend: sim                 # sim | sim:<socket path> | socketcan:<interface>
  speed_m_s: 0.20
  settle_timeout_s: 30
  workspace:
    min_m: [-0.20, -0.60, -0.30]
    max_m: [0.90, 0.60, 0.90]
    approach_axis_base: [1, 0, 0]   # the tool points at the targets, base +x
    max_tilt_deg: 45
    max_speed_m_s: 0.25
  T_base_flange_home:          # 0.4 m ahead of the base, 0.3 m up, tool along base +x
    rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    translation_m: [0.40, 0.0, 0.30]
acquisition:
  exposure_us: 2000            # starting point of the auto-exposure search
  bracket_frames: 4
  bracket_ratio: 4
  frame_timeout_s: 60
targets:
  os_lid:                      # the teach point: 2.5 deg and 17 mm off (the tag boards need no good prior)
    T_base_target:
      rotation: [[0.139161207288, -0.000913562321, -0.990269318817],
                 [-0.989927478532, 0.026161002018, -0.139137303487],
                 [0.026033548246, 0.999657324976, 0.002736236180]]
      translation_m: [0.762, -0.259, 0.257]
placement:                     # pick_place: where the lid goes (docs/protocol.md, "Tag boards")
  os_lid:
    onto: os_container
    T_base_onto:               # the OS container as surveyed (= the world's below)
      rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]
      translation_m: [0.80, 0.30, 0.30]
    T_onto_target:             # the seated lid: its top face 20 mm out of the OS face centre, upright
      rotation: [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
      translation_m: [0.0, 0.0, 0.020]
    hover_m: 0.10              # over the lid before the grasp and over the seat before the place
simulation:
  seed: 11
  # Arm telemetry noise (1 sigma), as sim-os.yaml (tests zero it for exact grading).
  arm_telemetry_noise: {position_m: 5.0e-6, rotation_deg: 5.0e-4}
  sun: {azimuth_deg: 40, elevation_deg: 30}
  world:                       # where the lid and the OS container really are
    os_lid:
      T_base_target:           # facing the arm, turned 6 deg about base z
        rotation: [[0.104528463268, 0, -0.994521895368],
                   [-0.994521895368, 0, -0.104528463268],
                   [0, 1, 0]]
        translation_m: [0.750, -0.250, 0.250]
    os_container:
      T_base_target:
        rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]
        translation_m: [0.80, 0.30, 0.30]
queue_depth: 4
heartbeat_s: 1.0
telemetry_hz: 20
images: {publish: true, downscale: 4}
