name: x
steps:
  - {name: a, command: set_exposure, params: {exposure_us: [1]}}
