# Paper Fig. 11: two bar magnets below a wider dish. Each maps its own spike
# pattern (Eq. 15 from its own origin); where the patterns meet they blend by
# field strength, and the spikes lean as the combined field does.
# Otherwise the same pipeline as graphs/ferrofluid.yaml.
# Outputs: out/two_magnets/run.mcap, frames/, contact_sheet.png, preview.gif.
clock: { dt: 0.001, duration: 1.5, seed: 1 }   # s

nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid        # Ferrotec EFH-1: 1210 kg/m³, 6 mPa·s, 0.029 N/m
      spacing: 0.001            # m: about 16,000 particles
      xsph: 0.05                # damps the settling of the initial lattice
      container: { kind: dish, center: [0, 0, 0], radius: 0.036, height: 0.012 }   # m
      fluid: { shape: cylinder, center: [0, 0, 0], radius: 0.036, height: 0.004 }  # m
    inputs: { force: force/force@prev }
    record: { every: 1/30s }    # per-particle streams at the frame rate: enough to replay surface, spikes and frames

  - id: magnet
    type: dipole_magnets
    params:
      magnets:
        - position: { keys: [[0.0, [-0.016, 0, -0.05]], [1.0, [-0.016, 0, -0.018]]], interp: smooth }   # m
          moment: [0, 0, 1.5]   # A·m²
          length: 0.02          # m, for the picture
          radius: 0.006         # m
        - position: { keys: [[0.0, [0.016, 0, -0.05]], [1.0, [0.016, 0, -0.018]]], interp: smooth }   # m
          moment: [0, 0, 1.5]   # A·m²
          length: 0.02          # m
          radius: 0.006         # m
    inputs: { particles: sph/particles }
    record: { every: 1/30s }

  - id: magnetization
    type: magnetization
    params:
      law: langevin             # M = Ms L(3 χ0 H / Ms)
      susceptibility: 1.5       # χ0
      saturation: 30000         # A/m
      theta: 0.25               # tree opening angle (default 0.22): H within 7e-4 of the direct solve on the heaped layer (BENCHMARKS.md, issue 19)
    inputs: { particles: sph/particles, h0: [magnet/h0] }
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
      magnets: magnet/magnets

  - id: frames
    type: render
    every: 1/30s
    params:
      width: 480                # px
      height: 360               # px
      dish_radius: 0.036        # m, as the container
      dish_height: 0.012        # m
    inputs: { mesh: spikes/mesh, magnets: magnet/magnets }
