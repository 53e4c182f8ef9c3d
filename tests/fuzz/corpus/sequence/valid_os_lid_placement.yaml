# OS lid pick-and-place (issue 14): localize the lid (tag36h11, four 30 mm tags) from its far
# viewpoint placed by the teach point, approach it far -> close (each estimate placing the next
# viewpoint), report the grasp pose, then pick it and set it down on the OS container (move
# over the seat, place). Error bounds apply against the simulator's truth
# (config/server/sim-lid.yaml: seed 11, sun 40/30, teach point 2.5 deg / 17 mm off); they are
# regression guards, about 2.5x the worst error measured over 1 run without arm telemetry noise
# and 1 with the shipped noise (ctest Egsed.OsLidPlacement..., sta console run): localize
# 0.0060 mm 0.0068 deg, far 0.0073 mm 0.0142 deg, close 0.0289-0.0532 mm 0.0376-0.0537 deg,
# placement 0.0317-0.0535 mm 0.0379-0.0537 deg; a threefold loss of accuracy fails. The grasp pose's error is the close estimate's (the grasp point is the lid
# origin and the pose error is taken there), so the close bound bounds it; the placement error
# is the lid's true landing pose against the true seat (the OS pose the daemon is given is the
# surveyed one, so it is the lid estimate's error carried to the seat).
name: os_lid_placement
description: >
  Pick the OS lid up where its tags put it and set it down on the OS container. The lid is
  localized from an auto-exposed HDR bracket at each viewpoint; the grasp comes from the close
  estimate; the OS container's pose is the configured (surveyed) one.
stop_on_failure: true
setup:
  - name: server_alive
    command: ping
    timeout_s: 10
  - name: idle_before
    command: get_status
    expect: {status_state: idle}
steps:
  - name: to_far
    command: move
    params: {target: os_lid, viewpoint: far}
    timeout_s: 60
  - name: localize_lid
    command: localize
    params: {target: os_lid}
    timeout_s: 600
    expect:
      result_status: ok
      archive_captures: 1
      truth_error: {translation_norm_mm: 0.015, rotation_norm_deg: 0.017}
  # Motion is rejected while busy, and a result goes out just before the server is idle again:
  # wait for idle before each motion command.
  - name: idle_before_approach
    command: get_status
    expect: {status_state: idle}
  - name: approach
    command: approach
    params: {target: os_lid}
    timeout_s: 1200
    expect:
      outcome: succeeded
      result_status: ok
      archive_captures: 2
      stages:
        far: {translation_norm_mm: 0.018, rotation_norm_deg: 0.035}
        close: {translation_norm_mm: 0.13, rotation_norm_deg: 0.13}
  - name: idle_before_pick
    command: get_status
    expect: {status_state: idle}
  - name: pick_place
    command: pick_place
    params: {target: os_lid}
    timeout_s: 120
    expect:
      outcome: succeeded
      archive_captures: 0
      placement_error: {translation_norm_mm: 0.13, rotation_norm_deg: 0.13}
  - name: idle_after
    command: get_status
    expect: {status_state: idle}
teardown:
  - name: retreat_to_far
    command: move
    params: {target: os_lid, viewpoint: far}
    timeout_s: 60
