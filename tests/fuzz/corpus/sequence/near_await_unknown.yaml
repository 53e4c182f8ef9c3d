name: x
steps:
  - {name: a, await: nothing}
