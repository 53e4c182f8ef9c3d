# sta-egsed on simulated hardware for the workbench tube hand-over (issue 14): as sim-os.yaml,
# with the workbench as the one target the simulated camera renders (tag36h11, four 40 mm
# tags); the daemon reports the tube rest point in the base frame.
# sequences/workbench_handover.yaml runs against it.
# Paths are relative to this file.
server_id: egsed-sim-workbench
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
  workbench:                   # the teach point: 2.5 deg and 17 mm off (the tag boards need no good prior)
    T_base_target:
      rotation: [[-0.165031814759, -0.000913562321, -0.986287820832],
                 [-0.985682563703, -0.034887537517, 0.164962854420],
                 [-0.034559857200, 0.999390827019, 0.004857071178]]
      translation_m: [0.690, 0.161, 0.192]
simulation:
  seed: 12
  # Arm telemetry noise (1 sigma), as sim-os.yaml (tests zero it for exact grading).
  arm_telemetry_noise: {position_m: 5.0e-6, rotation_deg: 5.0e-4}
  sun: {azimuth_deg: -30, elevation_deg: 50}
  world:                       # where the workbench really is
    workbench:
      T_base_target:           # facing the arm, turned -8 deg about base z
        rotation: [[-0.139173100960, 0, -0.990268068742],
                   [-0.990268068742, 0, 0.139173100960],
                   [0, 1, 0]]
        translation_m: [0.700, 0.150, 0.200]
queue_depth: 4
heartbeat_s: 1.0
telemetry_hz: 20
images: {publish: true, downscale: 4}
