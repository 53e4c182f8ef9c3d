# Abort during motion: a slow move is started in the background, abort preempts it, the move
# ends `aborted`, the arm stops, and the server takes new commands at once.
name: abort_during_motion
description: Abort preempts a running move, stops the arm, and leaves the server idle and responsive.
stop_on_failure: true
setup:
  - name: to_far
    command: move
    params: {target: bit_carousel, viewpoint: far}
    timeout_s: 60
steps:
  - name: slow_move
    command: move
    params: {target: bit_carousel, viewpoint: close, speed_m_s: 0.02}
    background: true
  - name: abort
    command: abort
    delay_s: 1.0
    timeout_s: 10
  - name: move_was_aborted
    await: slow_move
    timeout_s: 10
    expect: {outcome: aborted}
  - name: idle_after_abort
    command: get_status
    expect: {status_state: idle}
  - name: still_responsive
    command: ping
    timeout_s: 5
  - name: moves_again
    command: move
    params: {target: bit_carousel, viewpoint: far}
    timeout_s: 60
