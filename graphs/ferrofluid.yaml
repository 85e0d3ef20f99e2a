# Paper Fig. 9: a bar magnet approaches a dish of ferrofluid from below.
# SPH carries the fluid; the magnet's field magnetizes every particle
# (Eq. 4–7); the Kelvin force (Eq. 9–11) pulls the fluid toward the magnet
# and is fed back into SPH one step later (@prev). Every 1/30 s the surface
# is reconstructed (Yu & Turk), Rosensweig spikes are synthesized on it
# where |M| > M_c (Eq. 12–16), and the frame is rendered: the spikes grow
# and multiply as the magnet comes closer.
# Outputs: out/ferrofluid/run.mcap, frames/, contact_sheet.png, preview.gif.
clock: { dt: 0.001, duration: 2.0, seed: 1 }   # s

nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid        # Ferrotec EFH-1: 1210 kg/m³, 6 mPa·s, 0.029 N/m
      spacing: 0.001            # m: about 11,300 particles
      xsph: 0.05                # damps the settling of the initial lattice
      container: { kind: dish, center: [0, 0, 0], radius: 0.03, height: 0.012 }   # m
      fluid: { shape: cylinder, center: [0, 0, 0], radius: 0.03, height: 0.004 }  # m
    inputs: { force: force/force@prev }
    record: { every: 1/30s }    # per-particle streams at the frame rate: enough to replay surface, spikes and frames

  - id: magnet
    type: dipole_magnets
    params:
      magnets:
        - position: { keys: [[0.0, [0, 0, -0.06]], [1.5, [0, 0, -0.02]]], interp: smooth }   # m
          moment: [0, 0, 2.0]   # A·m²: a strong NdFeB bar magnet
          length: 0.02          # m, for the picture
          radius: 0.006         # m
    inputs: { particles: sph/particles }
    record: { every: 1/30s }

  - id: magnetization
    type: magnetization
    params:
      law: langevin             # M = Ms L(3 χ0 H / Ms)
      susceptibility: 1.5       # χ0
      saturation: 30000         # A/m
      theta: 0.25               # tree opening angle (default 0.22): H within 8e-4 of the direct solve on the heaped layer (BENCHMARKS.md, issue 19)
      m2l_theta: 0.6            # cell–cell expansions at 2.4 θ (default 2.05 θ): 3 % off the magnetization, as accurate once the fluid heaps
      rebuild_distance: 1.0     # spacings a particle may move before the trees are rebuilt (default 0.75): once heaped (the coupled bench, 40,960) half the rebuilds, 6 % off the magnetization, H within 8.3e-4; here no change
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
      dish_radius: 0.03         # m, as the container
      dish_height: 0.012        # m
    inputs: { mesh: spikes/mesh, magnets: magnet/magnets }
