# Validation case of the magnetics: a sphere of linear ferrofluid (χ = 1) in
# the uniform field of Helmholtz coils, which fades in over the first 5 ms.
# Analytic answer inside: M = 3χ/(3+χ)·H0 = 7.5 kA/m, H = H0 − M/3 = 7.5 kA/m.
# A uniform field exerts no Kelvin force on the bulk: `force` is ~0 inside.
clock: { dt: 0.001, steps: 10 }
nodes:
  - id: sphere
    type: lattice
    params:
      shape: sphere
      center: [0, 0, 0]   # m
      radius: 0.01        # m
      spacing: 0.001      # m
  - id: coils
    type: uniform_field
    params:
      field: { keys: [[0.0, [0, 0, 0]], [0.005, [0, 0, 10000]]], interp: smooth }   # A/m
    inputs: { particles: sphere/particles }
  - id: magnetization
    type: magnetization
    params:
      susceptibility: 1.0   # χ
      tolerance: 1.0e-4     # relative residual
    inputs: { particles: sphere/particles, h0: [coils/h0] }
  - id: force
    type: magnetic_force
    inputs: { particles: sphere/particles, h: magnetization/h, m: magnetization/m }
