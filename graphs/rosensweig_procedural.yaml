# The procedural counterpart of graphs/rosensweig.yaml (issue 22): the same
# 3 mm layer in the same dish and the same uniform field ramp, but the layer
# is a still lattice and its spikes are synthesized (the paper's way, Eq.
# 13-16) instead of grown by the fluid. One step per frame: its frames and
# contact sheet are at the fields of rosensweig.yaml's frames, for the side-
# by-side pictures in the README (docs/rosensweig.md).
clock: { dt: 0.1, duration: 1.6 }   # s: one frame every 0.1 s of the ramp (0 to 1.5 s)

nodes:
  - id: fluid
    type: lattice
    params:
      shape: cylinder
      center: [0, 0, 0.0005]    # m, base half a spacing above the dish floor
      radius: 0.0445            # m
      height: 0.0025            # m: top particles at 3 mm less half a spacing
      spacing: 0.001            # m
      density: 1210             # kg/m³

  - id: field
    type: uniform_field
    params:
      field: { keys: [[0.0, [0, 0, 0]], [0.2, [0, 0, 6000]], [1.7, [0, 0, 15000]]] }   # A/m, as rosensweig.yaml
    inputs: { particles: fluid/particles }

  - id: magnetization
    type: magnetization
    params:
      law: linear
      susceptibility: 1.5
    inputs: { particles: fluid/particles, h0: [field/h0] }

  - id: surface
    type: surface
    inputs: { particles: fluid/particles }

  - id: spikes
    type: spikes
    params:
      density: 1210             # kg/m³
      surface_tension: 0.029    # N/m
      chi: 1.5
    inputs:
      mesh: surface/mesh
      particles: fluid/particles
      h: magnetization/h
      m: magnetization/m
      magnets: field/magnets

  - id: frames
    type: render
    params:
      width: 480                # px
      height: 360               # px
      dish_radius: 0.045        # m
      dish_height: 0.012        # m
      sheet_frames: 8
    inputs: { mesh: spikes/mesh, magnets: field/magnets }
