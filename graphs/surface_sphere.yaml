# A ball of particles -> surface mesh (Yu & Turk anisotropic kernels) -> PLY sequence.
# ferroflow run graphs/surface_sphere.yaml  writes OUT/meshes/frame_0001.ply, ...
clock: { dt: 0.001, steps: 2 }
nodes:
  - id: fluid
    type: lattice
    params:
      shape: sphere
      center: [0, 0, 0]   # m
      radius: 0.01        # m
      spacing: 0.001      # m
  - id: surface
    type: surface
    params:
      mode: anisotropic
      cell_size: 0.5      # × particle spacing
    inputs: { particles: fluid/particles }
  - id: ply
    type: export_mesh
    params: { format: ply, folder: meshes }
    inputs: { mesh: surface/mesh }
  - id: obj
    type: export_mesh
    params: { format: obj, folder: meshes }
    inputs: { mesh: surface/mesh }
