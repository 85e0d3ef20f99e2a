# An electromagnet under a dish of ferrofluid, the paper's future work
# (controlling the field with electric currents): the coil is a plugin node
# (build it first: `cargo build --release -p ferroflow-electromagnet`). Its
# current ramps on from 0.2 s, off from 1.0 s and on again, reversed, from
# 1.4 s; the spikes rise, fall and rise again (a reversed field gives the
# same spikes: M follows H). The coil's field is the Biot–Savart field of
# its winding (`sheet`: the closed form of a uniform current sheet; `turns`
# sums 500 exact loop fields, ~150x slower). At 4 A the centre of the coil
# sees 40 kA/m, the bottom of the fluid above it about 21 kA/m and its
# surface about 16 kA/m (the finite-solenoid formula on the axis). At 6 A
# and more the SPH surface itself turns lumpy under the sustained field.
# Outputs: out/electromagnet/run.mcap, frames/, contact_sheet.png, preview.gif.
clock: { dt: 0.001, duration: 2.0, seed: 1 }   # s
plugins:
  # Relative to this file; the platform's prefix/suffix (lib*.so) are added.
  - ../target/release/ferroflow_electromagnet
nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid        # Ferrotec EFH-1: 1210 kg/m³, 6 mPa·s, 0.029 N/m
      spacing: 0.001            # m: about 11,300 particles
      xsph: 0.05
      container: { kind: dish, center: [0, 0, 0], radius: 0.03, height: 0.012 }   # m
      fluid: { shape: cylinder, center: [0, 0, 0], radius: 0.03, height: 0.004 }  # m
    inputs: { force: force/force@prev }
    record: { every: 1/30s }

  - id: coil
    type: electromagnet
    params:
      turns: 500
      model: sheet
      radius: 0.02              # m
      length: 0.03              # m
      position: [0, 0, -0.02]   # m: the top of the winding 5 mm below the dish
      axis: [0, 0, 1]
      current:                  # A: ramps on, off, on reversed (a fast switch throws the fluid)
        keys: [[0, 0], [0.2, 0], [0.5, 4], [1.0, 4], [1.2, 0], [1.4, 0], [1.7, -4], [2.0, -4]]
        interp: smooth
    inputs: { particles: sph/particles }
    record: { every: 1/30s }

  - id: magnetization
    type: magnetization
    params:
      law: langevin             # M = Ms L(3 χ0 H / Ms)
      susceptibility: 1.5       # χ0
      saturation: 30000         # A/m
    inputs: { particles: sph/particles, h0: [coil/h0] }
    record: { every: 1/30s }

  - id: force
    type: magnetic_force
    inputs: { particles: sph/particles, h: magnetization/h, m: magnetization/m }
    record: { every: 1/30s }

  - id: surface
    type: surface
    every: 1/30s
    inputs: { particles: sph/particles }

  - id: spikes
    type: spikes
    every: 1/30s
    params:
      density: 1210             # kg/m³, as the SPH preset
      surface_tension: 0.029    # N/m, as the SPH preset
      chi: 1.5                  # as magnetization's χ0
      beta: 1.5e-7              # m²/A (Eq. 14)
    inputs:
      mesh: surface/mesh
      particles: sph/particles
      h: magnetization/h
      m: magnetization/m
      magnets: coil/magnets

  - id: frames
    type: render
    every: 1/30s
    params:
      width: 480                # px
      height: 360               # px
      dish_radius: 0.03         # m, as the container
      dish_height: 0.012        # m
    inputs: { mesh: spikes/mesh, magnets: coil/magnets }
