# The renderer on its own: a plate whose cone-shaped spikes rise over one
# second (a stand-in for the spike node's surface), in the dish, above a
# magnet. Writes out/render_spiked_plate/frames/frame_0001.png, ..., the
# contact sheet and an animated preview; `scenes` writes POV-Ray files.
clock: { dt: 0.02, duration: 1.0 }
nodes:
  - id: plate
    type: mesh_shape
    params:
      shape: spiked_plate
      center: [0, 0, 0.004]     # m, just above the dish bottom
      radius: 0.048             # m
      resolution: 400           # quads per side
      spike_spacing: 0.0118     # m, 2λc/√3 for ρ = 1020 kg/m³, σ = 0.0265 N/m
      spike_height: { keys: [[0.0, 0.0], [0.8, 0.007]], interp: smooth }   # m
  - id: frames
    type: render
    every: 0.1s
    inputs: { mesh: plate/mesh }
    params:
      samples: 4
      camera_position: { keys: [[0.0, [0.085, -0.1, 0.07]], [1.0, [0.06, -0.11, 0.085]]] }   # m
  - id: scenes
    type: povray
    every: 0.5s
    inputs: { mesh: plate/mesh }
    params: { render: if_available }
