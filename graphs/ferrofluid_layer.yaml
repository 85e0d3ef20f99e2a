# A resting layer of ferrofluid in the dish above a bar magnet, as a still:
# particles -> field and magnetization -> surface (Yu & Turk anisotropic
# kernels) -> Rosensweig spikes -> rendered frame and a PLY of the spiked mesh.
# The particles are a static lattice (no SPH): it shows the surface and spike
# stages on their own. Writes OUT/frames/frame_0001.png and OUT/meshes/frame_0001.ply.
clock: { dt: 0.001, steps: 1 }
nodes:
  - id: fluid
    type: lattice
    params:
      shape: cylinder
      center: [0, 0, 0.0005]  # m, base just above the dish bottom
      radius: 0.045           # m
      height: 0.006           # m
      spacing: 0.0015         # m
      density: 1020           # kg/m³
  - id: magnet
    type: dipole_magnets
    params:
      magnets:
        - position: [0, 0, -0.02]   # m
          moment: [0, 0, 4.0]       # A·m²
    inputs: { particles: fluid/particles }
  - id: magnetization
    type: magnetization
    params: { susceptibility: 0.8 }
    inputs: { particles: fluid/particles, h0: [magnet/h0] }
  - id: surface
    type: surface
    params: { mode: anisotropic, cell_size: 0.5 }   # × particle spacing
    inputs: { particles: fluid/particles }
  - id: spikes
    type: spikes
    inputs:
      mesh: surface/mesh
      particles: fluid/particles
      h: magnetization/h
      m: magnetization/m
      magnets: magnet/magnets
  - id: frames
    type: render
    params: { samples: 4, preview: "", contact_sheet: "" }
    inputs: { mesh: spikes/mesh, magnets: magnet/magnets }
  - id: export
    type: export_mesh
    params: { format: ply, folder: meshes }
    inputs: { mesh: spikes/mesh }
