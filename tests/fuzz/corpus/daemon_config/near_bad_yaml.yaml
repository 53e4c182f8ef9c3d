server_id: egsed-sim
icd_dir: icd
dds:
  domain: 0
  config: dds.xml
archive_dir: archive
camera:
  backend: sim
  model: icd/camera/sta_reference_camera.yaml
  sim_scale: 1.0
  sim_real_time: false
  render_threads: 2
arm:
  backend: sim
  speed_m_s: 0.20
  settle_timeout_s: 30
  workspace:
    min_m: [-0.20, -0.60, -0.30]
    max_m: [0.90, 0.60, 0.90]
    approach_axis_base: [1, 0, 0]
    max_tilt_deg: 45
    max_speed_m_s: 0.25
  T_base_flange_home:
    rotation: [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]
    translation_m: [0.40, 0.0, 0.30]
acquisition:
  exposure_us: 2000
  bracket_frames: 4
  bracket_ratio: 4
  frame_timeout_s: 60
targets:
  bit_carousel:
    T_base_target:
      rotation: [[0.012380087268, -0.015577847828, -0.999802012449],
                 [-0.999706064635, -0.021036985475, -0.012051123337],
                 [-0.020845089848, 0.999657329238, -0.015833708664]]
      translation_m: [0.812, -0.009, 0.307]
simulation:
  seed: 7
 
 
  arm_telemetry_noise: {position_m: 5.0e-6, rotation_deg: 5.0e-4}
  sun: {azimuth_deg: 25, elevation_deg: 35}
  world:
    bit_carousel:
      T_base_target:
        rotation: [[0, 0, -1], [-1, 0, 0], [0, 1, 0]]
        translation_m: [0.80, 0.0, 0.30]
queue_depth: 4
heartbeat_s: 1.0
telemetry_hz: 20
images: {publish: true, downscale: 4
