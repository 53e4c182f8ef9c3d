# Bit Carousel progressive approach: far (0.5 m) -> intermediate (0.1 m) -> close (0.03 m),
# each estimate placing the next viewpoint. Error bounds apply against the simulator's truth.
# They are regression guards for the shipped simulation (seed 7, sun 25/35), about 2.5x the
# worst error measured over 7 runs with the shipped arm telemetry noise and 2 without
# (ctest Egsed.FullProgressive...): far 0.00125 mm 0.00266 deg (every run), intermediate
# 0.0005-0.0020 mm 0.0004-0.0020 deg, close 0.0004-0.0012 mm 0.0005-0.0012 deg; a threefold
# loss of accuracy fails. The published mean errors (0.83 / 0.33 / 0.41 mm) are 300x looser.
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
        far: {translation_norm_mm: 0.0032, rotation_norm_deg: 0.0067}
        intermediate: {translation_norm_mm: 0.0051, rotation_norm_deg: 0.0051}
        close: {translation_norm_mm: 0.0031, rotation_norm_deg: 0.0030}
  - name: idle_after
    command: get_status
    expect: {status_state: idle}
teardown:
  - name: retreat_to_far
    command: move
    params: {target: bit_carousel, viewpoint: far}
    timeout_s: 60
