# Exposure sweep: fixed exposures a factor 4 apart, one archived frame each, then one
# auto-exposed HDR bracket, all at the far viewpoint of the Bit Carousel.
name: exposure_sweep
description: Single frames at fixed exposures from 100 us to 25.6 ms, then an auto-exposed bracket.
stop_on_failure: false
setup:
  - name: to_far
    command: move
    params: {target: bit_carousel, viewpoint: far}
    timeout_s: 60
steps:
  - {name: frame_100us, command: acquire, params: {target: bit_carousel, exposure_us: 100}, timeout_s: 120, expect: {archive_captures: 1}}
  - {name: frame_400us, command: acquire, params: {target: bit_carousel, exposure_us: 400}, timeout_s: 120, expect: {archive_captures: 1}}
  - {name: frame_1600us, command: acquire, params: {target: bit_carousel, exposure_us: 1600}, timeout_s: 120, expect: {archive_captures: 1}}
  - {name: frame_6400us, command: acquire, params: {target: bit_carousel, exposure_us: 6400}, timeout_s: 120, expect: {archive_captures: 1}}
  - {name: frame_25600us, command: acquire, params: {target: bit_carousel, exposure_us: 25600}, timeout_s: 120, expect: {archive_captures: 1}}
  - {name: out_of_range, command: set_exposure, params: {exposure_us: 5000000}, expect: {outcome: rejected, error_contains: "exposure_us"}}
  - {name: hdr_bracket, command: acquire_hdr, params: {target: bit_carousel}, timeout_s: 300, expect: {archive_captures: 1}}
