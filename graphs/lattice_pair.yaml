# Two static lattices side by side: a sphere and a cylinder. They do not
# depend on each other, so they run at the same time on two threads; the
# recording-determinism check runs this graph with 1 and 2 threads.
clock: { dt: 0.001, steps: 8 }
nodes:
  - id: sphere
    type: lattice
    params:
      shape: sphere
      center: [0, 0, 0]   # m
      radius: 0.01        # m
      spacing: 0.001      # m
  - id: puddle
    type: lattice
    params:
      shape: cylinder
      center: [0.05, 0, 0]  # m, centre of the base
      radius: 0.02          # m
      height: 0.004         # m
      spacing: 0.001        # m
