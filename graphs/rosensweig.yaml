# The Rosensweig instability grown by the fluid itself (issue 22): a 3 mm
# layer of oil-based ferrofluid (Ferrotec EFH-1 preset, chi = 1.5 linear)
# in a flat dish 90 mm across (9.2 critical wavelengths) in a uniform
# vertical field ramped slowly through the critical value. No `spikes`
# node: every crest on the surface is grown by SPH + magnetization + force.
#
# Linear theory (Cowley & Rosensweig 1967; docs/rosensweig.md):
#   k_c = sqrt(rho g / sigma) = 639.8 1/m, lambda_c = 2 pi / k_c = 9.82 mm,
#   M_c^2 = (2/mu0)(1 + 1/mu_r) sqrt(rho g sigma), mu_r = 1 + chi = 2.5:
#   M_c = 6.43 kA/m, inside the layer H_in = M_c/chi = 4.29 kA/m, applied
#   H0_c = H_in + M_c = 10.71 kA/m (a wide layer in a normal field: B is
#   continuous, H_in = H0 / (1 + chi)).
# The ramp: 0 to 6 kA/m (0.56 H0_c) by 0.2 s while the initial lattice
# settles, then 6 kA/m per s, to 14.1 kA/m (1.31 H0_c) at the end, 1.55 s.
# The dish is wide because onset starts at the wall (a finite layer's field
# is strongest at its rim) and its front then runs inward: in a 60 mm dish
# it reached the central disk first and set its wavelength (2.5-3 lambda_c),
# in this one the centre goes unstable on its own (docs/rosensweig.md).
# 19,128 particles at 1 mm spacing; 14 min on 2 cores.
clock: { dt: 0.001, duration: 1.55, seed: 1 }   # s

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
    type: uniform_field
    params:
      field: { keys: [[0.0, [0, 0, 0]], [0.2, [0, 0, 6000]], [1.7, [0, 0, 15000]]] }   # A/m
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
    every: 0.1s                 # 16 frames, at the fields of graphs/rosensweig_procedural.yaml
    params:
      width: 480                # px
      height: 360               # px
      dish_radius: 0.045        # m, as the container
      dish_height: 0.012        # m
      sheet_frames: 8
    inputs: { mesh: surface/mesh, magnets: field/magnets }
