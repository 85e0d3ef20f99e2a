use ferroflow_nodes::surface::{SurfaceParams, anisotropy, grid, marching, scenes};
use std::time::Instant;
fn cpu() -> f64 {
    let st = std::fs::read_to_string("/proc/self/stat").unwrap();
    let f: Vec<&str> = st.rsplit(')').next().unwrap().split_whitespace().collect();
    (f[11].parse::<f64>().unwrap() + f[12].parse::<f64>().unwrap()) * 10.0
}
fn main() {
    let p = if std::env::var("LAYER").is_ok() {
        scenes::resting_layer(0.0025)
    } else {
        scenes::dam_break_frame(40960, 0.0025)
    };
    let d = SurfaceParams::default();
    let s = p.spacing;
    for aniso in [true, false] {
        let mut acc = [0.0f64; 3];
        let reps = 10;
        for _ in 0..reps {
            let kp = anisotropy::KernelParams {
                anisotropic: aniso,
                h: d.kernel_radius * s,
                r: d.neighborhood_radius * s,
                lambda: d.smoothing,
                inflation: d.inflation,
                k_r: d.k_r,
                k_s: d.k_s,
                k_n: d.k_n,
                n_eps: d.n_eps,
                volume: p.particle_volume(),
            };
            let c0 = cpu();
            let t0 = Instant::now();
            let k = anisotropy::build_kernels(&p.positions, &kp);
            let t1 = Instant::now();
            let c1 = cpu();
            let g = grid::DensityGrid::build(&k, d.cell_size * s, 1.0).unwrap();
            let t2 = Instant::now();
            let c2 = cpu();
            let m = marching::triangulate(&g, d.iso_level);
            let t3 = Instant::now();
            let c3 = cpu();
            acc[0] += c1 - c0;
            acc[1] += c2 - c1;
            acc[2] += c3 - c2;
            let _ = (t0, t1, t2, t3, &m);
            let ext: f32 = k
                .iter()
                .map(|k| k.half_extent.x * k.half_extent.y * k.half_extent.z)
                .sum::<f32>()
                / k.len() as f32
                / (s * s * s);
            if false {
                println!(
                    "aniso {aniso}: kernels {:.1} ms, grid {:.1} ms, mc {:.1} ms; tris {} mean bbox vol {ext:.1} s^3",
                    (t1 - t0).as_secs_f64() * 1e3,
                    (t2 - t1).as_secs_f64() * 1e3,
                    (t3 - t2).as_secs_f64() * 1e3,
                    m.triangles.len()
                );
            }
        }
        println!(
            "aniso {aniso}: CPU ms per call: kernels {:.0}, grid {:.0}, mc {:.0}",
            acc[0] / reps as f64,
            acc[1] / reps as f64,
            acc[2] / reps as f64
        );
    }
}
