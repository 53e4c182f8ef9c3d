# OS lid pick-and-place (issue 14): localize the lid (tag36h11, four 30 mm tags) from its far
# viewpoint placed by the teach point, approach it far -> close (each estimate placing the next
# viewpoint), report the grasp pose, then pick it and set it down on the OS container (move
# over the seat, place). Error bounds apply against the simulator's truth
# (config/server/sim-lid.yaml: seed 11, sun 40/30, teach point 2.5 deg / 17 mm off); they are
# regression guards, about 2.5x the worst error measured (ctest Egsed.OsLidPlacement...):
# BOUNDS-MEASURED. The grasp pose's error is the close estimate's (the grasp point is the lid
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
      truth_error: {translation_norm_mm: 1.0, rotation_norm_deg: 0.1}
  - name: approach
    command: approach
    params: {target: os_lid}
    timeout_s: 1200
    expect:
      outcome: succeeded
      result_status: ok
      archive_captures: 2
      stages:
        far: {translation_norm_mm: 1.0, rotation_norm_deg: 0.1}
        close: {translation_norm_mm: 1.0, rotation_norm_deg: 0.1}
  - name: pick_place
    command: pick_place
    params: {target: os_lid}
    timeout_s: 120
    expect:
      outcome: succeeded
      archive_captures: 0
      placement_error: {translation_norm_mm: 1.0, rotation_norm_deg: 0.1}
  - name: idle_after
    command: get_status
    expect: {status_state: idle}
teardown:
  - name: retreat_to_far
    command: move
    params: {target: os_lid, viewpoint: far}
    timeout_s: 60
