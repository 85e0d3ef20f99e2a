# An electromagnet under a ferrofluid layer: the coil (a plugin node, built
# with `cargo build --release -p ferroflow-electromagnet`) switches on at
# 0.25 s, off at 1.0 s and on again, reversed, at 1.4 s. Its field at the
# fluid is the Biot–Savart sum of 500 exact loop fields; at 8 A the centre
# of the coil sees about 69 kA/m and the layer above it about 15–25 kA/m.
#
# Once `magnetization`, `magnetic_force`, `surface` and `spikes` are on
# main, this graph grows into the full pipeline: `magnetization.inputs.h0:
# [coil/h0]` (alongside or instead of `dipole_magnets` outputs) and
# `spikes.inputs.magnets: coil/magnets`; the spikes then rise and fall with
# the current.
clock: { dt: 0.001, duration: 2.0 }
plugins:
  # Relative to this file; the platform's prefix/suffix (lib*.so) are added.
  - ../target/release/ferroflow_electromagnet
nodes:
  - id: fluid
    type: lattice
    params:
      shape: box
      min: [-0.02, -0.02, 0.0]     # m
      max: [0.02, 0.02, 0.005]     # m
      spacing: 0.001               # m
      density: 1200                # kg/m³
  - id: coil
    type: electromagnet
    params:
      turns: 500
      model: turns                 # exact turn sum; `sheet` (closed form) is ~150x faster for moving fluid
      radius: 0.025                # m
      length: 0.03                 # m
      position: [0, 0, -0.025]     # m: top of the winding 1 cm below the layer
      axis: [0, 0, 1]
      current:                     # A: on, off, on reversed
        keys: [[0, 0], [0.25, 0], [0.3, 8], [1.0, 8], [1.05, 0], [1.4, 0], [1.45, -8], [2.0, -8]]
    inputs: { particles: fluid/particles }
