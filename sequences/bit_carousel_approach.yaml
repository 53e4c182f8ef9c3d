# Bit Carousel progressive approach: far (0.5 m) -> intermediate (0.1 m) -> close (0.03 m),
# each estimate placing the next viewpoint. Error bounds apply against the simulator's truth
# (about 3-5x the published mean errors, for a single sun direction).
name: bit_carousel_progressive_approach
description: >
  Progressive approach of the Bit Carousel from the teach point. Every stage localizes from an
  auto-exposed HDR bracket; the next viewpoint is computed from the estimate.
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
    params: {target: bit_carousel}
    timeout_s: 1200
    expect:
      outcome: succeeded
      result_status: ok
      archive_captures: 3
      stages:
        far: {translation_norm_mm: 4.0, rotation_norm_deg: 1.5}
        intermediate: {translation_norm_mm: 1.5, rotation_norm_deg: 1.0}
        close: {translation_norm_mm: 1.5, rotation_norm_deg: 1.0}
  - name: idle_after
    command: get_status
    expect: {status_state: idle}
teardown:
  - name: retreat_to_far
    command: move
    params: {target: bit_carousel, viewpoint: far}
    timeout_s: 60
