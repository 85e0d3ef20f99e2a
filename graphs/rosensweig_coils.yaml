# The Rosensweig instability grown by the fluid itself (issue 22), in the
# field of a Helmholtz coil pair instead of a uniform one: the layer, dish,
# fluid and measurement of graphs/rosensweig.yaml (3 mm of the EFH-1 preset,
# chi = 1.5, in a 90 mm dish; H0_c = 10.71 kA/m, lambda_c = 9.82 mm), but the
# field of two 60 mm loops 60 mm apart, as over a real experiment's dish:
# within 0.6 % of the centre's out to 20 mm from the axis (the pattern
# node's disk), 0.97 at 30 mm, 0.88 at 40, 0.80 at the wall (45 mm). In a
# uniform field the layer goes unstable first at the dish wall (0.97 H0_c)
# and that front sets the central wavelength; here the wall stays below
# onset and the centre goes unstable by itself, at the applied field held
# at 1.073 H0_c from 0.7 s: RMS height > 1 spacing at 0.77 s with the
# centre's H0 at 1.008 H0_c (docs/rosensweig.md, "A coil pair").
# 19,128 particles at 1 mm spacing; about 8 min on 2 cores.
clock: { dt: 0.001, duration: 0.9, seed: 1 }   # s

nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid        # Ferrotec EFH-1: 1210 kg/m³, 6 mPa·s, 0.029 N/m
      spacing: 0.001            # m
      xsph: 0.05                # damps the settling of the initial lattice
      contact_angle: 0.0        # rad: the oil-based fluid wets the dish (adhesion; without it the layer draws back from the wall)
      surface_tension: 0.0105   # N/m: the SPH's surface tension at 1 mm is 2.75 x its parameter (drop oscillation, docs/rosensweig.md), so the fluid's is the preset's 0.029
      container: { kind: dish, center: [0, 0, 0], radius: 0.045, height: 0.012 }   # m
      fluid: { shape: cylinder, center: [0, 0, 0], radius: 0.045, height: 0.003 }  # m
    # The Kelvin body force, and M for the magnetic normal traction mu0 M_n^2/2
    # at the free surface that the body force misses (docs/rosensweig.md).
    inputs: { force: force/force@prev, magnetization: magnetization/m@prev }
    record: { every: 1/30s }

  - id: field
    type: coils
    params:
      # A Helmholtz pair (spacing = radius) centred on the layer's mid-height
      # (z = 1.5 mm): at the centre H = 0.7155 N I / a = 11.93 A/m per
      # ampere-turn. The current ramps to 503 A-turns (6.0 kA/m, 0.56 H0_c)
      # by 0.2 s, to 964 (11.5 kA/m, 1.073 H0_c) by 0.7 s, then holds.
      coils:
        - { center: [0, 0, -0.0285], radius: 0.06, turns: 100, current: { keys: [[0.0, 0], [0.2, 5.03], [0.7, 9.64], [3.0, 9.64]] } }   # m, A
        - { center: [0, 0, 0.0315], radius: 0.06, turns: 100, current: { keys: [[0.0, 0], [0.2, 5.03], [0.7, 9.64], [3.0, 9.64]] } }
    inputs: { particles: sph/particles }
    record: { every: 1/30s }

  - id: magnetization
    type: magnetization
    params:
      law: linear
      susceptibility: 1.5       # chi
    inputs: { particles: sph/particles, h0: [field/h0] }
    record: { every: 1/30s }

  - id: force
    type: magnetic_force
    inputs: { particles: sph/particles, h: magnetization/h, m: magnetization/m }
    record: { every: 1/30s }

  - id: pattern
    type: surface_pattern
    every: 1/30s                # with the recording of its inputs, so `replay --recompute pattern` sees what the run saw
    params:
      radius: 0.02              # m: the central disk, 2.5 lambda_c inside the wall
      susceptibility: 1.5       # as magnetization's chi
    inputs: { particles: sph/particles, h0: field/h0, m: magnetization/m }

  - id: surface
    type: surface
    every: 0.1s
    inputs: { particles: sph/particles }

  - id: frames
    type: render
    every: 0.1s                 # 9 frames
    params:
      width: 480                # px
      height: 360               # px
      dish_radius: 0.045        # m, as the container
      dish_height: 0.012        # m
      sheet_frames: 8
    inputs: { mesh: surface/mesh, magnets: field/magnets }
