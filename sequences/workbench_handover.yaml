# Workbench tube hand-over (issue 14): approach the workbench (tag36h11, four 40 mm tags)
# far -> close from the teach point, each estimate placing the next viewpoint, and report the
# tube rest point (targets/workbench.yaml tube_rest) in the base frame with its covariance.
# Error bounds apply against the simulator's truth (config/server/sim-workbench.yaml: seed 12,
# sun -30/50, teach point 2.5 deg / 17 mm off); they are regression guards, about 2.5x the
# worst error measured over 1 run without arm telemetry noise and 1 with the shipped noise
# (ctest Egsed.WorkbenchHandover..., sta console run): far 0.0004 mm 0.0019 deg, tube rest
# 0.0007 mm; close 0.0022-0.0053 mm 0.0070-0.0076 deg, tube rest 0.0029-0.0060 mm. Far is
# floored at 0.010 mm / 0.010 deg: 2.5x would be 1 um, below the arm telemetry's own 5 um noise
# that the estimate's base-frame pose carries. The reported tube rest sigma (0.15-0.18 mm per
# axis) is mostly the camera calibration's share, which the simulated camera does not have.
name: workbench_handover
description: >
  Progressive approach of the workbench; the tube rest point where the tube is laid, in the
  arm base frame, from the close estimate.
stop_on_failure: true
setup:
  - name: server_alive
    command: ping
    timeout_s: 10
  - name: idle_before
    command: get_status
    expect: {status_state: idle}
steps:
  - name: approach
    command: approach
    params: {target: workbench}
    timeout_s: 1200
    expect:
      outcome: succeeded
      result_status: ok
      archive_captures: 2
      stages:
        far: {translation_norm_mm: 0.010, rotation_norm_deg: 0.010, tube_rest_error_mm: 0.010}
        close: {translation_norm_mm: 0.013, rotation_norm_deg: 0.019, tube_rest_error_mm: 0.015}
  - name: idle_after
    command: get_status
    expect: {status_state: idle}
teardown:
  - name: retreat_to_far
    command: move
    params: {target: workbench, viewpoint: far}
    timeout_s: 60
