# sta-egsed on simulated hardware: the in-process arm simulator over a CAN socket pair and
# the simulated camera rendering the world below as seen from the simulated arm's true pose.
# Paths are relative to this file.
server_id: egsed-sim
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
    keep_out:                       # never entered by the flange origin, along any move's path
      - name: arm_base_column       # the arm's own base (config/arm/workspace.yaml)
        cylinder: {center_xy_m: [0.0, 0.0], radius_m: 0.05, z_min_m: -0.30, z_max_m: 0.15}
  T_base_flange_home:          # 0.4 m ahead of the base, 0.3 m up, tool along base +x
    rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    translation_m: [0.40, 0.0, 0.30]
acquisition:
  exposure_us: 2000            # starting point of the auto-exposure search
  bracket_frames: 4
  bracket_ratio: 4
  frame_timeout_s: 60
targets:
  bit_carousel:                # the teach point: what the arm believes (the prior)
    T_base_target:
      rotation: [[0.012380087268, -0.015577847828, -0.999802012449],
                 [-0.999706064635, -0.021036985475, -0.012051123337],
                 [-0.020845089848, 0.999657329238, -0.015833708664]]
      translation_m: [0.812, -0.009, 0.307]
simulation:
  seed: 7
  # Arm telemetry noise (1 sigma). Drawn per telemetry frame at wall-clock ticks, so with noise
  # the intermediate and close stages differ run to run at the micrometre level; 0 and 0 make
  # a whole approach bit-identical (docs/daemon.md, "Reproducibility").
  arm_telemetry_noise: {position_m: 5.0e-6, rotation_deg: 5.0e-4}
  sun: {azimuth_deg: 25, elevation_deg: 35}
  world:                       # where the target really is (the teach point is 1.7 deg, 16 mm off)
    bit_carousel:
      T_base_target:
        rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]
        translation_m: [0.80, 0.0, 0.30]
queue_depth: 4
heartbeat_s: 1.0
telemetry_hz: 20
images: {publish: true, downscale: 4}
