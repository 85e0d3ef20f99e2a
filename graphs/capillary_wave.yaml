# The flat layer's own surface tension, measured (issue 22,
# docs/rosensweig.md "A standing wave on the layer"): the Rosensweig graph's
# fluid (same preset, surface tension parameter, spacing, wetting and XSPH),
# 3 mm deep in a box 30 mm long, settled for 0.3 s and then kicked with the
# velocity of one standing wave of wavelength 10 mm (k = 628 1/m, near k_c).
# Linear theory for a layer of depth d: ρ ω² / (k tanh kd) = ρ g + σ k², so
# the swing's period gives the σ the Rosensweig pattern feels: 58.4 ms at
# σ = 0.029 N/m, 63.5 ms at 0.020, 70.5 ms at 0.0105 (the gravity wave
# alone: 81.9 ms).
# `ferroflow bench --case capillary_wave` runs this graph twice (as set and
# without surface tension, the SPH's own gravity wave), fits the swing of
# the surface's cos(k x) mode and reports the period and σ (FF_WAVE_SET for
# overrides, e.g. `sph.spacing=0.00075` or `field.field=[0,0,6000]`).
# Measured (2026-12-21): 46.6 ms, σ 0.067 N/m, 6.4 × the parameter: this
# thin wetting layer is stiffer than its surface tension; 6 mm deep, 1.0 ×.
# Walls at half the spacing (`sph.boundary_spacing=0.0005`): 3.2 ×; at
# h = 2.5 spacings 1.58 × on these walls, 1.04 × on those (docs/rosensweig.md).
# 1,350 particles at 1 mm spacing; 4 s a run on 2 cores.
clock: { dt: 0.001, duration: 0.7, seed: 1 }   # s

nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid        # Ferrotec EFH-1: 1210 kg/m³, 6 mPa·s, 0.029 N/m
      spacing: 0.001            # m
      xsph: 0.05                # as the Rosensweig graph
      contact_angle: 0.0        # rad: wets the walls, as the Rosensweig graph
      surface_tension: 0.0105   # N/m: the Rosensweig graph's parameter
      container: { kind: box, min: [0, 0, 0], max: [0.03, 0.015, 0.012], open_top: true }   # m
      fluid:
        shape: box
        min: [0, 0, 0]          # m
        max: [0.03, 0.015, 0.003]
        wave: { speed: 0.03, wavelength: 0.01, at: 0.3 }   # m/s at the crests (about 0.3 mm of swing), m, s (after the lattice has settled)
    inputs: { force: force/force@prev, magnetization: magnetization/m@prev }
    record: { every: 0.001s }

  - id: field
    type: uniform_field
    params:
      field: [0, 0, 0]          # A/m: none; set one (e.g. [0, 0, 6000]) to soften the wave
    inputs: { particles: sph/particles }

  - id: magnetization
    type: magnetization
    params: { law: linear, susceptibility: 1.5 }
    inputs: { particles: sph/particles, h0: [field/h0] }
    record: { every: 0.001s }

  - id: force
    type: magnetic_force
    inputs: { particles: sph/particles, h: magnetization/h, m: magnetization/m }
