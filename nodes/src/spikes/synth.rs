//! Spike synthesis on one frame: area, origins and tips, refinement, heights,
//! displacement along the field, volume correction.

use ferroflow_engine::stream::{Magnets, Mesh};
use glam::{DVec2, Vec3};
use rayon::prelude::*;

use super::grid::{PointGrid, TriangleGrid};
use super::mapping::{self, Surface, TipLattice, TraceContext};
use super::pattern::Pattern;
use super::refine;
use super::sample::{FieldSample, ParticleSampler};
use super::volume;

/// Everything the synthesis reads besides the mesh and fields (SI units).
#[derive(Clone, Debug)]
pub struct SpikeSettings {
    /// Height field and its wavenumber.
    pub pattern: Pattern,
    /// Threshold of the mapping area M_c, A/m (Eq. 16 or an override).
    pub m_c: f64,
    /// α of Eq. 15: tip spacing l = α / |H(x0)|, A.
    pub alpha: f64,
    /// Largest angle between a spike and the surface normal, rad.
    pub max_lean: f32,
    /// Floor on the tip spacing l, m.
    pub min_tip_spacing: f64,
    /// β of Eq. 14: C0 = β |H|, m²/A.
    pub beta: f64,
    /// Cap on C0, m.
    pub max_amplitude: f64,
    /// Cap on C0 relative to the tip spacing l.
    pub amplitude_per_spacing: f64,
    /// Upward unit direction (against gravity).
    pub up: Vec3,
    /// Smallest n·up of a free-surface triangle or vertex.
    pub free_surface_cos: f32,
    /// Width of the fade-in of the spikes above M_c, as a fraction of M_c.
    pub taper: f32,
    /// Angle of the first symmetry axis about the normal, rad.
    pub orientation: f32,
    /// Most tips per axis.
    pub max_rings: usize,
    /// Mesh vertices wanted between two neighbouring tips.
    pub vertices_per_spike: f32,
    /// Shortest edge refinement makes, m.
    pub min_edge: f32,
    /// Most vertices refinement may make.
    pub max_vertices: usize,
    /// Patterns of several sources blend with weights |H_source|^p.
    pub blend_exponent: f32,
    /// Restore the enclosed volume after the spikes.
    pub preserve_volume: bool,
}

/// The inputs of one frame. `h` and `m` are index-aligned with `positions`.
pub struct SpikeInputs<'a> {
    /// The surface.
    pub mesh: &'a Mesh,
    /// Particle positions, m.
    pub positions: &'a [Vec3],
    /// Particle spacing, m.
    pub spacing: f32,
    /// H at the particles, A/m.
    pub h: &'a [Vec3],
    /// M at the particles, A/m.
    pub m: &'a [Vec3],
    /// Field sources.
    pub magnets: &'a Magnets,
}

/// What one frame's synthesis did.
#[derive(Clone, Debug, Default)]
pub struct SpikeReport {
    /// One lattice per source that has an origin in the mapping area.
    pub lattices: Vec<TipLattice>,
    /// Largest |M| over the particles, A/m.
    pub max_m: f64,
    /// Enclosed volume of the input mesh, m³.
    pub volume_before: f64,
    /// Enclosed volume after the spikes, before the correction, m³.
    pub volume_spiked: f64,
    /// Enclosed volume of the output, m³.
    pub volume_after: f64,
    /// Vertices refinement added.
    pub vertices_added: usize,
    /// Whether `max_vertices` cut refinement short.
    pub refinement_capped: bool,
    /// Vertices displaced by spikes.
    pub vertices_spiked: usize,
}

impl SpikeReport {
    /// Tips over all lattices.
    pub fn tip_count(&self) -> usize {
        self.lattices.iter().map(|l| l.tips.len()).sum()
    }
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    if e1 <= e0 {
        return if x >= e0 { 1.0 } else { 0.0 };
    }
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

/// Direction a spike stands in: along the field line (Fig. 7, feature 3),
/// outward, turned back toward the normal `n` where it leans more than
/// `max_lean` (rad) so neighbouring spikes do not lie over each other.
pub fn lean_direction(field: Option<Vec3>, n: Vec3, max_lean: f32) -> Vec3 {
    let Some(mut d) = field else { return n };
    if d.dot(n) < 0.0 {
        d = -d;
    }
    if d.dot(n) >= max_lean.cos() {
        return d;
    }
    match (d - n * d.dot(n)).try_normalize() {
        Some(t) => n * max_lean.cos() + t * max_lean.sin(),
        None => n,
    }
}

/// Synthesizes the spikes of one frame: returns the spiked mesh and a report.
pub fn synthesize(inp: &SpikeInputs, s: &SpikeSettings) -> (Mesh, SpikeReport) {
    let mesh = inp.mesh;
    let mut report = SpikeReport {
        max_m: inp.m.iter().map(|m| m.length() as f64).fold(0.0, f64::max),
        ..Default::default()
    };
    let center = volume::centroid(&mesh.vertices);
    report.volume_before = volume::enclosed_volume(&mesh.vertices, &mesh.triangles, center);
    report.volume_spiked = report.volume_before;
    report.volume_after = report.volume_before;
    let m_c = s.m_c as f32;
    // Below the critical field nothing happens at all.
    if report.max_m <= s.m_c || mesh.triangles.is_empty() {
        return (mesh.clone(), report);
    }
    // Outward is where the enclosed volume says it is: a mesh wound clockwise
    // (negative volume) has its faces and computed normals turned around.
    let orient = if report.volume_before < 0.0 {
        -1.0f32
    } else {
        1.0
    };
    let geometric: Vec<Vec3> = volume::vertex_normals(&mesh.vertices, &mesh.triangles)
        .into_iter()
        .map(|n| n * orient)
        .collect();
    let normals = if mesh.normals.len() == mesh.vertices.len() {
        // Given normals (smoother, from the reconstruction) when they point outward too.
        let agree: f32 = mesh
            .normals
            .iter()
            .zip(&geometric)
            .map(|(a, b)| a.dot(*b))
            .sum();
        let sign = if agree < 0.0 { -1.0 } else { 1.0 };
        mesh.normals
            .iter()
            .map(|n| (*n * sign).try_normalize().unwrap_or(Vec3::Z))
            .collect()
    } else {
        geometric
    };
    let sampler = ParticleSampler::new(inp.positions, inp.h, inp.m, inp.spacing);
    let free_tri: Vec<bool> = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
            (b - a)
                .cross(c - a)
                .try_normalize()
                .is_some_and(|n| orient * n.dot(s.up) > s.free_surface_cos)
        })
        .collect();
    let vertex_weight = |n: Vec3, m: f32| {
        smoothstep(m_c, m_c * (1.0 + s.taper), m)
            * smoothstep(s.free_surface_cos, s.free_surface_cos + 0.2, n.dot(s.up))
    };
    let samples: Vec<_> = mesh.vertices.par_iter().map(|&x| sampler.at(x)).collect();
    let weight: Vec<f32> = (0..mesh.vertices.len())
        .map(|i| vertex_weight(normals[i], samples[i].m))
        .collect();
    if weight.iter().all(|&w| w <= 0.0) {
        return (mesh.clone(), report);
    }

    // Origins and tips, on the input surface (refinement does not move it).
    let surface = Surface {
        vertices: &mesh.vertices,
        triangles: &mesh.triangles,
        normals: &normals,
        grid: TriangleGrid::new(&mesh.vertices, &mesh.triangles, &free_tri),
    };
    let ctx = TraceContext {
        sampler: &sampler,
        magnets: inp.magnets,
        pattern: &s.pattern,
        m_c,
        max_rings: s.max_rings,
        orientation: s.orientation,
        up: s.up,
    };
    let (lo, hi) = mesh
        .vertices
        .iter()
        .fold((Vec3::MAX, Vec3::MIN), |(a, b), v| (a.min(*v), b.max(*v)));
    let mid = 0.5 * (lo + hi);
    let mut origins: Vec<(Option<usize>, Vec3, Vec3)> = Vec::new();
    let best_vertex = |near: Option<Vec3>| {
        (0..mesh.vertices.len())
            .filter(|&i| weight[i] > 0.0)
            .min_by(|&a, &b| {
                let key = |i: usize| match near {
                    Some(p) => mesh.vertices[i].distance_squared(p),
                    None => -samples[i].m,
                };
                key(a).total_cmp(&key(b))
            })
            .map(|i| (mesh.vertices[i], normals[i]))
    };
    for (i, src) in inp.magnets.sources.iter().enumerate() {
        let reach = src.position.distance(mid) + lo.distance(hi);
        let o = mapping::origin_on_axis(&surface, &ctx, src.position, src.axis(), reach)
            .or_else(|| best_vertex(Some(src.position)));
        if let Some((x, n)) = o {
            origins.push((Some(i), x, n));
        }
    }
    if inp.magnets.sources.is_empty()
        && let Some((x, n)) = best_vertex(None)
    {
        origins.push((None, x, n));
    }
    for (src, x0, n0) in origins {
        let h0 = sampler.at(x0).h.length();
        let l = (s.alpha / h0 as f64).max(s.min_tip_spacing) as f32;
        if !(h0 > 0.0 && l.is_finite() && l > 0.0) {
            continue;
        }
        report
            .lattices
            .push(mapping::trace(&surface, &ctx, src, x0, n0, h0, l));
    }
    if report.lattices.is_empty() {
        return (mesh.clone(), report);
    }

    // Refinement where spikes go (issue 7, item 8).
    let step = report
        .lattices
        .iter()
        .map(|l| l.step)
        .fold(f32::INFINITY, f32::min);
    let target = (step / s.vertices_per_spike).max(s.min_edge);
    let mut vertices = mesh.vertices.clone();
    let mut triangles = mesh.triangles.clone();
    let mut region: Vec<bool> = triangles
        .iter()
        .map(|t| t.iter().any(|&i| weight[i as usize] > 0.0))
        .collect();
    let n0 = vertices.len();
    let r = refine::refine(
        &mut vertices,
        &mut triangles,
        &mut region,
        target,
        s.max_vertices.max(n0),
    );
    report.vertices_added = vertices.len() - n0;
    report.refinement_capped = r.capped;
    let mut normals = normals;
    refine::extend_attribute(&mut normals, &r.parents, |a, b| {
        (a + b).try_normalize().unwrap_or(a)
    });
    // New vertices take the mean of their parents' samples: linear along the
    // coarse edges, whose length is about a particle spacing.
    let mut samples = samples;
    refine::extend_attribute(&mut samples, &r.parents, |a, b| FieldSample {
        h: 0.5 * (a.h + b.h),
        m: 0.5 * (a.m + b.m),
    });
    let mut weight = weight;
    weight.extend((n0..vertices.len()).map(|i| vertex_weight(normals[i], samples[i].m)));

    // Texture coordinates of every spiked vertex in each lattice (Fig. 7).
    let eligible: Vec<bool> = weight.iter().map(|&w| w > 0.0).collect();
    let vgrid = PointGrid::new(&vertices, (0.5 * step).max(target));
    let tex: Vec<Vec<Option<DVec2>>> = report
        .lattices
        .par_iter()
        .map(|lat| mapping::texture_coordinates(lat, &s.pattern, &vertices, &vgrid, &eligible))
        .collect();

    // Heights (Eq. 13 or 12), amplitude (Eq. 14), displacement along the field.
    let lattices = &report.lattices;
    let sources = &inp.magnets.sources;
    let displacement: Vec<Option<Vec3>> = (0..vertices.len())
        .into_par_iter()
        .map(|v| {
            if !eligible[v] {
                return None;
            }
            let x = vertices[v];
            // Eq. 14 with its caps: an absolute one and one relative to the tip spacing.
            let c0 = (s.beta * samples[v].h.length() as f64).min(s.max_amplitude);
            let (mut zs, mut ws) = (0.0f64, 0.0f64);
            for (lat, t) in lattices.iter().zip(&tex) {
                let Some(t) = t[v] else { continue };
                let w = match lat.source {
                    Some(i) if lattices.len() > 1 => {
                        (sources[i].approx_h_at(x).length() as f64).powf(s.blend_exponent as f64)
                    }
                    _ => 1.0,
                };
                let c = c0.min(s.amplitude_per_spacing * lat.step as f64);
                zs += w * c * s.pattern.height(t.x, t.y);
                ws += w;
            }
            if ws <= 0.0 {
                return None;
            }
            let dir = lean_direction(ctx.field_direction(x), normals[v], s.max_lean);
            Some(dir * (weight[v] as f64 * zs / ws) as f32)
        })
        .collect();
    let mut carried = vec![0.0f32; vertices.len()];
    for (v, d) in displacement.iter().enumerate() {
        if let Some(d) = d {
            vertices[v] += *d;
            carried[v] = weight[v];
            report.vertices_spiked += 1;
        }
    }
    report.volume_spiked = volume::enclosed_volume(&vertices, &triangles, center);

    // Volume (beyond the paper): lower the surrounding free surface by a common δ.
    if s.preserve_volume {
        let free: Vec<f32> = normals
            .iter()
            .map(|n| smoothstep(s.free_surface_cos, s.free_surface_cos + 0.2, n.dot(s.up)))
            .collect();
        let around: Vec<f32> = free
            .iter()
            .zip(&carried)
            .map(|(f, c)| f * (1.0 - c))
            .collect();
        // Projected areas the two weightings can move; with too little surrounding
        // surface (spikes everywhere) the whole free surface is lowered instead.
        let areas = volume::vertex_area_vectors(&vertices, &triangles);
        let moved = |w: &[f32]| {
            areas
                .iter()
                .zip(w)
                .map(|(a, &w)| a.dot(s.up.as_dvec3()) * w as f64)
                .sum::<f64>()
        };
        let weights = if moved(&around) > 0.05 * moved(&free) {
            &around
        } else {
            &free
        };
        volume::restore_volume(
            &mut vertices,
            &triangles,
            weights,
            s.up,
            report.volume_before,
            center,
            1e-5,
        );
    }
    report.volume_after = volume::enclosed_volume(&vertices, &triangles, center);
    let normals = volume::vertex_normals(&vertices, &triangles)
        .into_iter()
        .map(|n| n * orient)
        .collect();
    (
        Mesh {
            vertices,
            normals,
            triangles,
        },
        report,
    )
}
