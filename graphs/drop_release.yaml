# Is the SPH ferrofluid a liquid? A drop held out of round by a field and
# released (issue 22, docs/rosensweig.md "A drop released from a field-held
# ellipsoid"). A sphere of the Rosensweig graph's fluid (same preset, surface
# tension parameter and spacing), R = 6.8 mm, without gravity, in a uniform
# vertical field of 3 kA/m from 0.1 s: the magnetization, the Kelvin force
# and the normal traction stretch it along the field. The field goes off at
# 0.6 s, and a liquid drop swings back through round and settles there:
# Rayleigh's l = 2 mode, period 2π √(ρR³/8σ), 0.22 s at σ = 0.04 N/m, damped
# at 5ν/R² = 0.5 1/s. A drop that stops short of round (it holds a shear
# stress) is a solid.
# `ferroflow bench --case drop_release` runs this graph and reports the
# quadrupole A = <z²> − <x² + y²>/2 of the particles after release, in
# units of its value at release (FF_DROP_SET for overrides, e.g.
# `sph.spacing=0.00075`).
# 1,357 particles at 1 mm spacing; about 20 s on 2 cores.
clock: { dt: 0.001, duration: 1.5, seed: 1 }   # s

nodes:
  - id: sph
    type: sph
    params:
      preset: ferrofluid        # Ferrotec EFH-1: 1210 kg/m³, 6 mPa·s, 0.029 N/m
      spacing: 0.001            # m
      gravity: [0, 0, 0]        # m/s²
      surface_tension: 0.0105   # N/m: the Rosensweig graph's parameter
      container: { kind: box, min: [-0.03, -0.03, -0.03], max: [0.03, 0.03, 0.03] }   # m
      fluid: { shape: sphere, center: [0, 0, 0], radius: 0.0068 }                     # m
    inputs: { force: force/force@prev, magnetization: magnetization/m@prev }
    record: { every: 0.004s }

  - id: field
    type: uniform_field
    params:
      # A/m: on by 0.1 s, off at 0.6 s.
      field: { keys: [[0.0, [0, 0, 0]], [0.1, [0, 0, 3000]], [0.6, [0, 0, 3000]], [0.601, [0, 0, 0]], [1.5, [0, 0, 0]]] }
    inputs: { particles: sph/particles }

  - id: magnetization
    type: magnetization
    params: { law: linear, susceptibility: 1.5 }
    inputs: { particles: sph/particles, h0: [field/h0] }

  - id: force
    type: magnetic_force
    inputs: { particles: sph/particles, h: magnetization/h, m: magnetization/m }
