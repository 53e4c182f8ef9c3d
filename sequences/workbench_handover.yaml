# Workbench tube hand-over (issue 14): approach the workbench (tag36h11, four 40 mm tags)
# far -> close from the teach point, each estimate placing the next viewpoint, and report the
# tube rest point (targets/workbench.yaml tube_rest) in the base frame with its covariance.
# Error bounds apply against the simulator's truth (config/server/sim-workbench.yaml: seed 12,
# sun -30/50, teach point 2.5 deg / 17 mm off); they are regression guards, about 2.5x the
# worst error measured (ctest Egsed.WorkbenchHandover...): BOUNDS-MEASURED.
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
        far: {translation_norm_mm: 1.0, rotation_norm_deg: 0.1, tube_rest_error_mm: 1.0}
        close: {translation_norm_mm: 1.0, rotation_norm_deg: 0.1, tube_rest_error_mm: 1.0}
  - name: idle_after
    command: get_status
    expect: {status_state: idle}
teardown:
  - name: retreat_to_far
    command: move
    params: {target: workbench, viewpoint: far}
    timeout_s: 60
