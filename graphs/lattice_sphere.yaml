# A sphere of static particles: the fixture of the magnetics checks.
clock: { dt: 0.001, duration: 0.01 }
nodes:
  - id: sphere
    type: lattice
    params:
      shape: sphere
      center: [0, 0, 0]   # m
      radius: 0.01        # m
      spacing: 0.001      # m
