name: x
steps:
  - name: a
    command: move
    params: {? [target] : bit_carousel, viewpoint: far}
