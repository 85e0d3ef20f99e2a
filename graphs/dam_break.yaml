# Dam break: a 1.6 × 1.6 × 2.0 m water column (32 × 32 × 40 = 40,960
# particles at 0.05 m, support radius 0.1 m) collapsing in a closed
# 4.0 × 1.6 × 3.0 m tank (z up). The `sph/dam_break` benchmark scene.
clock: { dt: 0.002, duration: 1.0 }   # s
nodes:
  - id: sph
    type: sph
    params:
      preset: water
      surface_tension: 0       # N/m; capillarity is negligible here (Bond number ρgL²/σ ≈ 5e5)
      spacing: 0.05            # m
      support_radius: 0.1      # m
      density_tolerance: 0.001 # mean compression 0.1 %
      min_iterations: 1
      container: { kind: box, min: [0, 0, 0], max: [4.0, 1.6, 3.0] }   # m
      fluid: { shape: box, min: [0, 0, 0], max: [1.6, 1.6, 2.0] }      # m
