name: x
steps:
  - {name: a, colmand: set_exposure, !params: {exposure_us: [1]}}
