# A 4 mm layer of oil-based ferrofluid (Ferrotec EFH-1 preset) resting in
# a round dish of 30 mm radius: no field, so it must stay flat and still.
# About 11,300 particles at 1 mm spacing.
clock: { dt: 0.001, duration: 1.0 }   # s
nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid
      spacing: 0.001          # m
      xsph: 0.05              # damps the settling of the initial lattice
      container: { kind: dish, center: [0, 0, 0], radius: 0.03, height: 0.012 }   # m
      fluid: { shape: cylinder, center: [0, 0, 0], radius: 0.03, height: 0.004 }  # m
