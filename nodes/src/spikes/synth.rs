//! Spike synthesis on one frame: area, origins and tips, refinement, heights,
//! displacement along the field, volume correction.

use ferroflow_engine::stream::{Magnets, Mesh};
use glam::{DVec2, Vec3};
use rayon::prelude::*;

use super::fluid::Critical;
use super::grid::{PointGrid, TriangleGrid};
use super::mapping::{self, Surface, TipLattice, TraceContext};
use super::pattern::Pattern;
use super::refine;
use super::sample::{FieldSample, ParticleSampler};
use super::tips::{self, Dynamics, Events, Site, Tracker};
use super::volume;

/// Everything the synthesis reads besides the mesh and fields (SI units).
#[derive(Clone, Debug)]
pub struct SpikeSettings {
    /// Height field and its wavenumber.
    pub pattern: Pattern,
    /// Nominal M_c, A/m: Eq. 16 at the fluid's χ, or the override (metrics, α).
    pub m_c: f64,
    /// M_c at a point (the threshold of the mapping area, the fade, the growth rate).
    pub critical: Critical,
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
    /// The fluid (for the growth rate of tracked tips).
    pub fluid: super::fluid::FluidParams,
    /// Kinematic viscosity ν of the fluid, m²/s.
    pub kinematic_viscosity: f64,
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
    /// Particle velocities, m/s (index-aligned with `positions`; may be
    /// empty: tracked tips then do not flow).
    pub velocities: &'a [Vec3],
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
    /// Births, deaths and merges of tracked tips (zero for lattice heights).
    pub events: Events,
    /// Largest M/M_c (local M_c) over the free surface; below the critical
    /// field an upper bound, max_m over the nominal M_c.
    pub supercriticality: f64,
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

/// Where the heights come from.
pub enum Heights<'a> {
    /// Each frame's traced lattice (the paper's §4.3): texture coordinates
    /// and the pattern's height field.
    Lattice,
    /// Tracked tips ([`tips`]) advanced to `time` (s), following the traced
    /// lattice as their sites; `square` picks the square profile.
    Tracked {
        /// The run's tips.
        tracker: &'a mut Tracker,
        /// Simulation time of this frame, s.
        time: f64,
        /// Rates and distances.
        dynamics: Dynamics,
        /// Square (else hexagonal) spike profile.
        square: bool,
    },
}

/// Synthesizes the spikes of one frame from its traced lattice: returns the
/// spiked mesh and a report.
pub fn synthesize(inp: &SpikeInputs, s: &SpikeSettings) -> (Mesh, SpikeReport) {
    synthesize_with(inp, s, Heights::Lattice)
}

/// The surface of one frame with what the synthesis reads off it.
struct Prepared<'a> {
    /// Outward unit vertex normals.
    normals: Vec<Vec3>,
    free_tri: Vec<bool>,
    samples: Vec<FieldSample>,
    sampler: ParticleSampler<'a>,
}

fn prepare<'a>(inp: &SpikeInputs<'a>, s: &SpikeSettings, volume_before: f64) -> Prepared<'a> {
    let mesh = inp.mesh;
    // Outward is where the enclosed volume says it is: a mesh wound clockwise
    // (negative volume) has its faces and computed normals turned around.
    let orient = if volume_before < 0.0 { -1.0f32 } else { 1.0 };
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
    let samples: Vec<_> = mesh.vertices.par_iter().map(|&x| sampler.at(x)).collect();
    Prepared {
        normals,
        free_tri,
        samples,
        sampler,
    }
}

/// Weight of the free surface at a vertex with normal `n` (0 on walls and floors).
fn free_weight(s: &SpikeSettings, n: Vec3) -> f32 {
    smoothstep(s.free_surface_cos, s.free_surface_cos + 0.2, n.dot(s.up))
}

/// Weight of the spikes at a vertex: the fade above M_c times the free surface.
fn spike_weight(s: &SpikeSettings, n: Vec3, f: &FieldSample) -> f32 {
    fade(s, f) * free_weight(s, n)
}

/// The fade of the spikes above the local M_c (0 below, 1 above (1 + taper) M_c).
fn fade(s: &SpikeSettings, f: &FieldSample) -> f32 {
    let m_c = s.critical.at(f.h.length(), f.m) as f32;
    smoothstep(m_c, m_c * (1.0 + s.taper), f.m)
}

/// The origins of the patterns and their traced lattices (Fig. 7, Eq. 15).
fn lattices(
    inp: &SpikeInputs,
    s: &SpikeSettings,
    surface: &Surface,
    ctx: &TraceContext,
    pre: &Prepared,
    weight: &[f32],
) -> Vec<TipLattice> {
    let mesh = inp.mesh;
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
                    None => -pre.samples[i].m,
                };
                key(a).total_cmp(&key(b))
            })
            .map(|i| (mesh.vertices[i], pre.normals[i]))
    };
    for (i, src) in inp.magnets.sources.iter().enumerate() {
        let reach = src.position.distance(mid) + lo.distance(hi);
        let o = mapping::origin_on_axis(surface, ctx, src.position, src.axis(), reach)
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
    let mut out = Vec::new();
    for (src, x0, n0) in origins {
        let h0 = pre.sampler.at(x0).h.length();
        let l = (s.alpha / h0 as f64).max(s.min_tip_spacing) as f32;
        if !(h0 > 0.0 && l.is_finite() && l > 0.0) {
            continue;
        }
        out.push(mapping::trace(surface, ctx, src, x0, n0, h0, l));
    }
    out
}

/// Amplitude C0 (m) at a surface point with field sample `f` and tip spacing `l`:
/// Eq. 14 with its caps, an absolute one and one relative to the spacing.
fn amplitude(s: &SpikeSettings, f: &FieldSample, l: f32) -> f64 {
    (s.beta * f.h.length() as f64)
        .min(s.max_amplitude)
        .min(s.amplitude_per_spacing * l as f64)
}

/// The refined mesh with its per-vertex normals, samples and weights.
struct Refined {
    vertices: Vec<Vec3>,
    triangles: Vec<[u32; 3]>,
    normals: Vec<Vec3>,
    samples: Vec<FieldSample>,
    weight: Vec<f32>,
}

/// Refines the triangles touching a vertex of positive `weight` toward
/// edges of `step` / vertices_per_spike (issue 7, item 8).
fn refine_where(
    mesh: &Mesh,
    s: &SpikeSettings,
    pre: &Prepared,
    weight: Vec<f32>,
    step: f32,
    report: &mut SpikeReport,
    weigh: impl Fn(Vec3, &FieldSample) -> f32,
) -> Refined {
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
    let mut normals = pre.normals.clone();
    refine::extend_attribute(&mut normals, &r.parents, |a, b| {
        (a + b).try_normalize().unwrap_or(a)
    });
    // New vertices take the mean of their parents' samples: linear along the
    // coarse edges, whose length is about a particle spacing.
    let mut samples = pre.samples.clone();
    refine::extend_attribute(&mut samples, &r.parents, |a, b| FieldSample {
        h: 0.5 * (a.h + b.h),
        m: 0.5 * (a.m + b.m),
    });
    let mut weight = weight;
    weight.extend((n0..vertices.len()).map(|i| weigh(normals[i], &samples[i])));
    Refined {
        vertices,
        triangles,
        normals,
        samples,
        weight,
    }
}

/// Heights (Eq. 13 or 12) from each lattice's texture coordinates, amplitude
/// (Eq. 14), as a displacement along the field at each eligible vertex.
fn lattice_displacement(
    inp: &SpikeInputs,
    s: &SpikeSettings,
    ctx: &TraceContext,
    lattices: &[TipLattice],
    r: &Refined,
) -> Vec<Option<Vec3>> {
    let step = lattices
        .iter()
        .map(|l| l.step)
        .fold(f32::INFINITY, f32::min);
    let target = (step / s.vertices_per_spike).max(s.min_edge);
    // Texture coordinates of every spiked vertex in each lattice (Fig. 7).
    let eligible: Vec<bool> = r.weight.iter().map(|&w| w > 0.0).collect();
    let vgrid = PointGrid::new(&r.vertices, (0.5 * step).max(target));
    let tex: Vec<Vec<Option<DVec2>>> = lattices
        .par_iter()
        .map(|lat| mapping::texture_coordinates(lat, &s.pattern, &r.vertices, &vgrid, &eligible))
        .collect();
    let sources = &inp.magnets.sources;
    (0..r.vertices.len())
        .into_par_iter()
        .map(|v| {
            if !eligible[v] {
                return None;
            }
            let x = r.vertices[v];
            let (mut zs, mut ws) = (0.0f64, 0.0f64);
            for (lat, t) in lattices.iter().zip(&tex) {
                let Some(t) = t[v] else { continue };
                let w = match lat.source {
                    Some(i) if lattices.len() > 1 => {
                        (sources[i].approx_h_at(x).length() as f64).powf(s.blend_exponent as f64)
                    }
                    _ => 1.0,
                };
                zs += w * amplitude(s, &r.samples[v], lat.step) * s.pattern.height(t.x, t.y);
                ws += w;
            }
            if ws <= 0.0 {
                return None;
            }
            let dir = lean_direction(ctx.field_direction(x), r.normals[v], s.max_lean);
            Some(dir * (r.weight[v] as f64 * zs / ws) as f32)
        })
        .collect()
}

/// This frame's sites: the lattices' tips (not those guessed past the
/// surface's edge), each with its target amplitude (Eq. 14, faded above
/// M_c) and growth rate. Where several sources' lattices overlap, a site
/// is kept only if no site of a stronger source (|H_source| there) lies
/// within half a spacing: one site per spike, the stronger pattern winning
/// (the lattice mode blends the patterns instead).
fn sites(
    s: &SpikeSettings,
    sampler: &ParticleSampler,
    magnets: &Magnets,
    lattices: &[TipLattice],
) -> Vec<Site> {
    let mut all: Vec<(f32, Site)> = Vec::new();
    for (g, lat) in lattices.iter().enumerate() {
        let mut keys: Vec<(i32, i32)> = lat.tips.keys().copied().collect();
        keys.sort_unstable();
        for k in keys {
            if lat.virtual_tips.contains(&k) {
                continue;
            }
            let x = lat.tips[&k];
            let f = sampler.at(x);
            let fade = fade(s, &f);
            let fl = &s.fluid;
            let strength = lat
                .source
                .and_then(|i| magnets.sources.get(i))
                .map_or(0.0, |src| src.approx_h_at(x).length());
            all.push((
                strength,
                Site {
                    position: x,
                    spacing: lat.step,
                    amplitude: (amplitude(s, &f, lat.step) * fade as f64) as f32,
                    growth_rate: tips::growth_rate(
                        f.m as f64,
                        s.critical.at(f.h.length(), f.m),
                        fl.delta_rho(),
                        fl.density,
                        fl.gravity,
                        fl.critical_wavenumber(),
                        s.kinematic_viscosity,
                    ) as f32,
                    lattice: g as u32,
                },
            ));
        }
    }
    if lattices.len() < 2 {
        return all.into_iter().map(|(_, s)| s).collect();
    }
    // Strongest first (stable: ties keep lattice order).
    all.sort_by(|a, b| b.0.total_cmp(&a.0));
    let mut kept: Vec<Site> = Vec::new();
    let cell = all
        .iter()
        .map(|(_, s)| s.spacing)
        .fold(0.0f32, f32::max)
        .max(1e-6);
    let mut buckets: super::grid::FxHashMap<(i32, i32, i32), Vec<usize>> = Default::default();
    let key = |p: Vec3| {
        let q = (p / cell).floor();
        (q.x as i32, q.y as i32, q.z as i32)
    };
    for (_, site) in all {
        let (kx, ky, kz) = key(site.position);
        let mut clash = false;
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    for &j in buckets
                        .get(&(kx + dx, ky + dy, kz + dz))
                        .into_iter()
                        .flatten()
                    {
                        let o = &kept[j];
                        clash |=
                            o.position.distance(site.position) < 0.5 * o.spacing.min(site.spacing);
                    }
                }
            }
        }
        if !clash {
            buckets.entry((kx, ky, kz)).or_default().push(kept.len());
            kept.push(site);
        }
    }
    kept
}

/// The fluid velocity at `x`: the particles' within two spacings, weighted (1 − r²/R²)².
fn flow_at(positions: &[Vec3], velocities: &[Vec3], grid: &PointGrid, r: f32, x: Vec3) -> Vec3 {
    let (mut w, mut v) = (0.0f32, Vec3::ZERO);
    grid.for_each_near(x, r, |i| {
        let d2 = positions[i as usize].distance_squared(x);
        if d2 < r * r {
            let q = 1.0 - d2 / (r * r);
            w += q * q;
            v += velocities[i as usize] * q * q;
        }
    });
    if w > 0.0 { v / w } else { Vec3::ZERO }
}

/// Advances the tracked tips to this frame (flow, sites, births, deaths, merges).
fn advance_tips(
    inp: &SpikeInputs,
    surface: &Surface,
    sites: &[Site],
    tracker: &mut Tracker,
    time: f64,
    dynamics: &Dynamics,
    up: Vec3,
) -> Events {
    let r = 2.0 * inp.spacing;
    let flows = inp.velocities.len() == inp.positions.len() && r > 0.0;
    let grid = PointGrid::new(if flows { inp.positions } else { &[] }, r.max(1e-6));
    let reach = sites.iter().map(|s| s.spacing).fold(2.0 * r, f32::max);
    tracker.update(
        time,
        sites,
        |x| {
            if flows {
                flow_at(inp.positions, inp.velocities, &grid, r, x)
            } else {
                Vec3::ZERO
            }
        },
        |x| surface.project(x, up, reach).map(|(p, _)| p),
        dynamics,
    )
}

/// Heights from the tracked tips' profiles, as a displacement along the
/// field at each free-surface vertex.
fn tip_displacement(
    s: &SpikeSettings,
    ctx: &TraceContext,
    tracker: &Tracker,
    square: bool,
    r: &Refined,
) -> Vec<Option<Vec3>> {
    let tips = &tracker.tips;
    let reach = tips.iter().map(|t| t.spacing).fold(0.0f32, f32::max);
    if tips.is_empty() || reach.is_nan() || reach <= 0.0 {
        return vec![None; r.vertices.len()];
    }
    let p: Vec<Vec3> = tips.iter().map(|t| t.position).collect();
    let grid = PointGrid::new(&p, reach);
    (0..r.vertices.len())
        .into_par_iter()
        .map(|v| {
            if r.weight[v] <= 0.0 {
                return None;
            }
            let x = r.vertices[v];
            let z = tips::height_at(tips, &grid, reach, x, square);
            if z == 0.0 {
                return None;
            }
            let dir = lean_direction(ctx.field_direction(x), r.normals[v], s.max_lean);
            Some(dir * (r.weight[v] * z))
        })
        .collect()
}

/// The vertices within one spacing of a tracked tip with height, weighted
/// by the free surface (the tips' heights already hold the fade above M_c),
/// and the smallest tip spacing: where to refine and displace.
fn tip_region(
    mesh: &Mesh,
    s: &SpikeSettings,
    pre: &Prepared,
    tracker: &Tracker,
) -> (Vec<f32>, f32) {
    let spacings = tracker.tips.iter().map(|t| t.spacing);
    let step = spacings.clone().fold(f32::INFINITY, f32::min);
    let reach = spacings.fold(0.0f32, f32::max);
    let p: Vec<Vec3> = tracker.tips.iter().map(|t| t.position).collect();
    let tgrid = PointGrid::new(&p, reach);
    let near_tip = |x: Vec3| {
        let mut near = false;
        tgrid.for_each_near(x, reach, |i| {
            let t = &tracker.tips[i as usize];
            near |= t.height > 0.0 && t.position.distance(x) < t.spacing;
        });
        near
    };
    let weight = (0..mesh.vertices.len())
        .map(|i| {
            if near_tip(mesh.vertices[i]) {
                free_weight(s, pre.normals[i])
            } else {
                0.0
            }
        })
        .collect();
    (weight, step)
}

/// Synthesizes the spikes of one frame with heights from `heights`.
pub fn synthesize_with(
    inp: &SpikeInputs,
    s: &SpikeSettings,
    heights: Heights,
) -> (Mesh, SpikeReport) {
    let mesh = inp.mesh;
    let mut report = SpikeReport {
        max_m: inp.m.iter().map(|m| m.length() as f64).fold(0.0, f64::max),
        ..Default::default()
    };
    let center = volume::centroid(&mesh.vertices);
    report.volume_before = volume::enclosed_volume(&mesh.vertices, &mesh.triangles, center);
    report.volume_spiked = report.volume_before;
    report.volume_after = report.volume_before;
    let tracked = matches!(heights, Heights::Tracked { .. });
    if mesh.triangles.is_empty() {
        return (mesh.clone(), report);
    }
    report.supercriticality = report.max_m / s.m_c;
    // Below the critical field nothing happens at all (tracked tips still decay).
    if report.max_m <= s.m_c && !tracked {
        return (mesh.clone(), report);
    }
    let pre = prepare(inp, s, report.volume_before);
    report.supercriticality = (0..mesh.vertices.len())
        .filter(|&i| free_weight(s, pre.normals[i]) > 0.0)
        .map(|i| {
            let f = &pre.samples[i];
            f.m as f64 / s.critical.at(f.h.length(), f.m)
        })
        .fold(0.0, f64::max);
    let weight: Vec<f32> = (0..mesh.vertices.len())
        .map(|i| spike_weight(s, pre.normals[i], &pre.samples[i]))
        .collect();
    let any = weight.iter().any(|&w| w > 0.0);
    if !any && !tracked {
        return (mesh.clone(), report);
    }
    // Origins and tips, on the input surface (refinement does not move it).
    let surface = Surface {
        vertices: &mesh.vertices,
        triangles: &mesh.triangles,
        normals: &pre.normals,
        grid: TriangleGrid::new(&mesh.vertices, &mesh.triangles, &pre.free_tri),
    };
    let ctx = TraceContext {
        sampler: &pre.sampler,
        magnets: inp.magnets,
        pattern: &s.pattern,
        critical: s.critical,
        max_rings: s.max_rings,
        orientation: s.orientation,
        up: s.up,
    };
    report.lattices = if any {
        lattices(inp, s, &surface, &ctx, &pre, &weight)
    } else {
        Vec::new()
    };
    let (vertices, triangles, displacement, carried_weight, spike_normals) = match heights {
        Heights::Lattice => {
            if report.lattices.is_empty() {
                return (mesh.clone(), report);
            }
            let step = report
                .lattices
                .iter()
                .map(|l| l.step)
                .fold(f32::INFINITY, f32::min);
            let r = refine_where(mesh, s, &pre, weight, step, &mut report, |n, f| {
                spike_weight(s, n, f)
            });
            let d = lattice_displacement(inp, s, &ctx, &report.lattices, &r);
            (r.vertices, r.triangles, d, r.weight, r.normals)
        }
        Heights::Tracked {
            tracker,
            time,
            dynamics,
            square,
        } => {
            let sites = sites(s, &pre.sampler, inp.magnets, &report.lattices);
            report.events = advance_tips(inp, &surface, &sites, tracker, time, &dynamics, s.up);
            if tracker.tips.iter().all(|t| t.height <= 0.0) {
                return (mesh.clone(), report);
            }
            let (weight, step) = tip_region(mesh, s, &pre, tracker);
            let r = refine_where(mesh, s, &pre, weight, step, &mut report, |n, _| {
                free_weight(s, n)
            });
            let d = tip_displacement(s, &ctx, tracker, square, &r);
            (r.vertices, r.triangles, d, r.weight, r.normals)
        }
    };
    let r = Refined {
        vertices,
        triangles,
        normals: spike_normals,
        samples: Vec::new(),
        weight: carried_weight,
    };
    let out = displace(s, r, &displacement, &mut report, center);
    (out, report)
}

/// Moves each vertex by its displacement, then restores the enclosed volume
/// (when asked); the report gets the volumes and the spiked vertex count.
fn displace(
    s: &SpikeSettings,
    r: Refined,
    displacement: &[Option<Vec3>],
    report: &mut SpikeReport,
    center: glam::DVec3,
) -> Mesh {
    let Refined {
        mut vertices,
        triangles,
        normals: spike_normals,
        weight,
        ..
    } = r;
    let mut carried = vec![0.0f32; vertices.len()];
    for (v, d) in displacement.iter().enumerate() {
        if let Some(d) = d {
            vertices[v] += *d;
            carried[v] = weight[v];
            report.vertices_spiked += 1;
        }
    }
    report.volume_spiked = volume::enclosed_volume(&vertices, &triangles, center);
    let normals = if s.preserve_volume {
        restore(
            s,
            &mut vertices,
            &triangles,
            &spike_normals,
            &carried,
            report.volume_before,
            center,
        )
    } else {
        volume::vertex_normals(&vertices, &triangles)
    };
    report.volume_after = volume::enclosed_volume(&vertices, &triangles, center);
    let normals = normals
        .into_iter()
        .map(|n| n * pre_orient(report.volume_before))
        .collect();
    Mesh {
        vertices,
        normals,
        triangles,
    }
}

fn pre_orient(volume_before: f64) -> f32 {
    if volume_before < 0.0 { -1.0 } else { 1.0 }
}

/// Volume (beyond the paper): lowers the surrounding free surface by a common
/// δ so the enclosed volume is `before` again; `normals` are the outward
/// normals before the spikes, `carried` each vertex's spike weight. Returns
/// the new vertex normals (unoriented).
fn restore(
    s: &SpikeSettings,
    vertices: &mut [Vec3],
    triangles: &[[u32; 3]],
    normals: &[Vec3],
    carried: &[f32],
    before: f64,
    center: glam::DVec3,
) -> Vec<Vec3> {
    let free: Vec<f32> = normals.iter().map(|n| free_weight(s, *n)).collect();
    let around: Vec<f32> = free
        .iter()
        .zip(carried)
        .map(|(f, c)| f * (1.0 - c))
        .collect();
    // Projected areas the two weightings can move; with too little surrounding
    // surface (spikes everywhere) the whole free surface is lowered instead.
    let areas = volume::vertex_area_vectors(vertices, triangles);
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
    volume::restore_volume(vertices, triangles, weights, s.up, before, center, 1e-5);
    volume::vertex_normals(vertices, triangles)
}
