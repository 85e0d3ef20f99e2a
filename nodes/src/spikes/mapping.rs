//! Mapping the height field onto the surface (§4.3, Fig. 7, Eq. 15).
//!
//! For one field source: the texture origin is where the line through the
//! source's centre along its axis meets the free surface (Fig. 7a); from
//! there each symmetry axis of the pattern is traced along the surface with
//! step l = α / |H(x0)| (Eq. 15): a step along the tangent, then the point is
//! moved to where the field line through it meets the surface (Fig. 7b).
//! Tips between two adjacent axes are interpolated from the two axes' n-th
//! tips (Fig. 7c). Axes stop one tip past the mapping area (|M| < M_c), so
//! the tapered edge of the area is still covered.
//!
//! Surface vertices get texture coordinates from the triangle of tips they
//! fall in: barycentric weights in that triangle, applied to the tips'
//! lattice positions in texture space (a piecewise-linear chart of the surface).

use std::collections::{HashMap, HashSet};

use ferroflow_engine::stream::Magnets;
use glam::{DVec2, Quat, Vec3};

use super::fluid::Critical;
use super::grid::{PointGrid, TriangleGrid};
use super::pattern::Pattern;
use super::sample::ParticleSampler;

/// The free surface the tips are traced on.
pub struct Surface<'a> {
    /// Vertex positions, m.
    pub vertices: &'a [Vec3],
    /// Triangles.
    pub triangles: &'a [[u32; 3]],
    /// Unit vertex normals.
    pub normals: &'a [Vec3],
    /// Ray-cast grid over the free-surface triangles only.
    pub grid: TriangleGrid,
}

impl Surface<'_> {
    /// Nearest point of the free surface on the line `x + t d` (|t| ≤ tmax) and its normal.
    pub fn project(&self, x: Vec3, d: Vec3, tmax: f32) -> Option<(Vec3, Vec3)> {
        let d = d.try_normalize()?;
        let hit = self
            .grid
            .cast_line(self.vertices, self.triangles, x, d, tmax)?;
        let t = self.triangles[hit.tri as usize];
        let n = self.normals[t[0] as usize] * hit.bary.x
            + self.normals[t[1] as usize] * hit.bary.y
            + self.normals[t[2] as usize] * hit.bary.z;
        Some((x + d * hit.t, n.try_normalize().unwrap_or(Vec3::Z)))
    }
}

/// What the tracing needs besides the surface.
pub struct TraceContext<'a> {
    /// Particle fields at surface points.
    pub sampler: &'a ParticleSampler<'a>,
    /// The sources (their summed field gives the field lines).
    pub magnets: &'a Magnets,
    /// The height field.
    pub pattern: &'a Pattern,
    /// Threshold of the mapping area: M_c at a point.
    pub critical: Critical,
    /// Most tips per axis.
    pub max_rings: usize,
    /// Angle of the first axis about the surface normal, rad, measured from `up`-rotated +x.
    pub orientation: f32,
    /// Upward direction (against gravity).
    pub up: Vec3,
}

impl TraceContext<'_> {
    /// Whether |M| at `x` exceeds M_c there (the mapping area).
    pub fn above_critical(&self, x: Vec3) -> bool {
        let f = self.sampler.at(x);
        f.m as f64 > self.critical.at(f.h.length(), f.m)
    }

    /// Unit direction of the field line at `x`: the sources' field, else the particles' H.
    pub fn field_direction(&self, x: Vec3) -> Option<Vec3> {
        self.magnets
            .approx_h_at(x)
            .try_normalize()
            .or_else(|| self.sampler.at(x).h.try_normalize())
    }
}

/// The tips of one source's pattern on the surface.
#[derive(Clone, Debug)]
pub struct TipLattice {
    /// Index of the source in `Magnets::sources` (None: no sources, strongest-M origin).
    pub source: Option<usize>,
    /// Texture origin x0 on the surface, m.
    pub origin: Vec3,
    /// |H(x0)|, A/m.
    pub h0: f32,
    /// Step l = α / |H(x0)| between tips, m (Eq. 15).
    pub step: f32,
    /// Tip positions on the surface by lattice coordinates (i, j).
    pub tips: HashMap<(i32, i32), Vec3>,
    /// Tips that fell past the surface's edge (kept where guessed, so the
    /// surface up to its edge is covered; never grown from).
    pub virtual_tips: HashSet<(i32, i32)>,
}

/// Where the line through `position` along `axis` meets the free surface
/// nearest to `position`, if that point is in the mapping area.
pub fn origin_on_axis(
    surface: &Surface,
    ctx: &TraceContext,
    position: Vec3,
    axis: Vec3,
    reach: f32,
) -> Option<(Vec3, Vec3)> {
    let (p, n) = surface.project(position, axis, reach)?;
    ctx.above_critical(p).then_some((p, n))
}

/// Tip positions bucketed by cells of the minimum separation, to keep a
/// grown lattice from folding over itself (on a heap, lattice lines that
/// run down opposite flanks or around it would land tips on tips).
struct TipSpacing {
    cell: f32,
    min_sq: f32,
    cells: HashMap<(i32, i32, i32), Vec<Vec3>>,
}

impl TipSpacing {
    fn new(min_distance: f32) -> TipSpacing {
        TipSpacing {
            cell: min_distance.max(1e-9),
            min_sq: min_distance * min_distance,
            cells: HashMap::new(),
        }
    }
    fn key(&self, p: Vec3) -> (i32, i32, i32) {
        let c = (p / self.cell).floor();
        (c.x as i32, c.y as i32, c.z as i32)
    }
    fn insert(&mut self, p: Vec3) {
        let k = self.key(p);
        self.cells.entry(k).or_default().push(p);
    }
    /// Whether a tip lies closer than the minimum distance to `p`.
    fn crowded(&self, p: Vec3) -> bool {
        let (x, y, z) = self.key(p);
        (-1..=1).any(|i| {
            (-1..=1).any(|j| {
                (-1..=1).any(|k| {
                    self.cells
                        .get(&(x + i, y + j, z + k))
                        .is_some_and(|c| c.iter().any(|q| q.distance_squared(p) < self.min_sq))
                })
            })
        })
    }
}

/// Most tips one lattice may hold (a guard against a tiny step on a huge surface).
pub const MAX_TIPS: usize = 200_000;

/// Places a tip guessed at `guess` (m): onto the surface along the field line
/// through it, if that lands within [0.3 l, 3 l] of `from`; else the guess
/// itself stays as a virtual tip past the surface's edge. Returns (position,
/// on the surface and inside the mapping area, on the surface).
fn place(
    surface: &Surface,
    ctx: &TraceContext,
    guess: Vec3,
    from: Vec3,
    fallback: Vec3,
    l: f32,
    tmax: f32,
) -> (Vec3, bool, bool, Vec3) {
    let dir = ctx.field_direction(guess).unwrap_or(fallback);
    let hit = surface
        .project(guess, dir, tmax)
        .or_else(|| surface.project(guess, fallback, tmax));
    match hit {
        Some((p, np)) if (0.3 * l..=3.0 * l).contains(&p.distance(from)) => {
            (p, ctx.above_critical(p), true, np)
        }
        _ => (guess, false, false, fallback),
    }
}

/// Traces the tips of one pattern from origin `x0` (normal `n0`) with step `l` (m).
///
/// 1. Each symmetry axis is traced with Eq. 15 until a tip leaves the mapping
///    area (that tip is kept) or the surface (a virtual tip is kept).
/// 2. Tips between adjacent axes on ring r interpolate the axes' r-th tips (Fig. 7c).
/// 3. "Repeatedly applying this operation to a mapping area" (§4.3): tips
///    still missing next to tips inside the area are stepped out by l along
///    the lattice line through them, until the area is covered; the ring
///    (lattice distance from the origin) is limited to `max_rings`.
pub fn trace(
    surface: &Surface,
    ctx: &TraceContext,
    source: Option<usize>,
    x0: Vec3,
    n0: Vec3,
    h0: f32,
    l: f32,
) -> TipLattice {
    let mut tips = HashMap::new();
    let mut open: HashSet<(i32, i32)> = HashSet::new();
    let mut virtual_tips = HashSet::new();
    tips.insert((0, 0), x0);
    open.insert((0, 0));
    let max_ring = ctx.max_rings as i32;
    // Tangent frame at x0: the first axis is +x (turned by `orientation` about `up`) in the tangent plane.
    let reference = Quat::from_axis_angle(ctx.up, ctx.orientation) * Vec3::X;
    let e1 = (reference - n0 * reference.dot(n0))
        .try_normalize()
        .or_else(|| (Vec3::Y - n0 * n0.y).try_normalize())
        .unwrap_or(Vec3::X);
    let e2 = n0.cross(e1);
    let (a1, a2) = ctx.pattern.lattice();
    let axes = ctx.pattern.axes();
    let mut reach = vec![0usize; axes.len()];
    for (s, ax) in axes.iter().enumerate() {
        let tv: DVec2 = a1 * ax[0] as f64 + a2 * ax[1] as f64;
        let ang = tv.y.atan2(tv.x) as f32;
        let mut d = e1 * ang.cos() + e2 * ang.sin();
        let (mut x, mut n) = (x0, n0);
        for ring in 1..=max_ring {
            // Eq. 15: x_n = x_{n-1} + l d_{n-1}, then onto the surface along the field line.
            let key = (ring * ax[0], ring * ax[1]);
            let (p, inside, on_surface, np) = place(surface, ctx, x + d * l, x, n, l, 2.0 * l);
            tips.insert(key, p);
            reach[s] = ring as usize;
            if !on_surface {
                virtual_tips.insert(key);
                break;
            }
            // d_n: the step direction carried into the tangent plane at s_n.
            let Some(dn) = (d - np * d.dot(np)).try_normalize() else {
                break;
            };
            (x, n, d) = (p, np, dn);
            if !inside {
                break;
            }
            open.insert(key);
        }
    }
    // Fig. 7c: tips between axes s and s+1 on ring r interpolate the two axes' r-th tips.
    for s in 0..axes.len() {
        let (p, q) = (axes[s], axes[(s + 1) % axes.len()]);
        let rings = reach[s].min(reach[(s + 1) % axes.len()]) as i32;
        for r in 2..=rings {
            let (tp, tq) = (tips[&(r * p[0], r * p[1])], tips[&(r * q[0], r * q[1])]);
            for j in 1..r {
                let key = ((r - j) * p[0] + j * q[0], (r - j) * p[1] + j * q[1]);
                let guess = tp.lerp(tq, j as f32 / r as f32);
                let tmax = (2.0 * l).max(0.5 * tp.distance(tq));
                let from = tp.lerp(tq, (j - 1) as f32 / r as f32);
                let spacing = tp.distance(tq) / r as f32;
                let (pt, inside, on_surface, _) =
                    place(surface, ctx, guess, from, n0, spacing.max(1e-9), tmax);
                tips.insert(key, pt);
                if !on_surface {
                    virtual_tips.insert(key);
                } else if inside {
                    open.insert(key);
                }
            }
        }
    }
    // Grow over the rest of the mapping area, one layer of neighbours at a
    // time; a grown tip nearer than l/2 to a tip already placed (the lattice
    // folding over itself) is left out, and growth stops there.
    let mut spacing = TipSpacing::new(0.5 * l);
    for (k, p) in &tips {
        if !virtual_tips.contains(k) {
            spacing.insert(*p);
        }
    }
    let ring_of = |k: (i32, i32)| ctx.pattern.ring(k.0, k.1);
    let mut frontier: Vec<(i32, i32)> = open.iter().copied().collect();
    while !frontier.is_empty() && tips.len() < MAX_TIPS {
        let mut candidates: Vec<(i32, i32)> = frontier
            .iter()
            .flat_map(|&(i, j)| axes.iter().map(move |d| (i + d[0], j + d[1])))
            .filter(|k| !tips.contains_key(k) && ring_of(*k) <= max_ring)
            .collect();
        candidates.sort_unstable();
        candidates.dedup();
        let mut added = Vec::new();
        for k in candidates {
            // The first lattice line through an open tip q1 = k − d with q2 = k − 2d known.
            let Some((q1, q2)) = axes.iter().find_map(|d| {
                let q1 = (k.0 - d[0], k.1 - d[1]);
                let q2 = (k.0 - 2 * d[0], k.1 - 2 * d[1]);
                (open.contains(&q1) && tips.contains_key(&q2)).then(|| (tips[&q1], tips[&q2]))
            }) else {
                continue;
            };
            let Some(d) = (q1 - q2).try_normalize() else {
                continue;
            };
            let n = ctx.field_direction(q1).unwrap_or(n0);
            let (p, inside, on_surface, _) = place(surface, ctx, q1 + d * l, q1, n, l, 2.0 * l);
            added.push((k, p, inside, on_surface));
        }
        frontier.clear();
        for (k, p, inside, on_surface) in added {
            if on_surface {
                if spacing.crowded(p) {
                    continue;
                }
                spacing.insert(p);
            }
            tips.insert(k, p);
            if !on_surface {
                virtual_tips.insert(k);
            } else if inside {
                open.insert(k);
                frontier.push(k);
            }
        }
    }
    TipLattice {
        source,
        origin: x0,
        h0,
        step: l,
        tips,
        virtual_tips,
    }
}

/// Texture coordinates (m) of each vertex covered by the lattice's tip
/// triangles, for the vertices with `eligible` set; `vgrid` buckets `vertices`.
pub fn texture_coordinates(
    lattice: &TipLattice,
    pattern: &Pattern,
    vertices: &[Vec3],
    vgrid: &PointGrid,
    eligible: &[bool],
) -> Vec<Option<DVec2>> {
    let mut best = vec![f32::NEG_INFINITY; vertices.len()];
    let mut tex = vec![None; vertices.len()];
    let l = lattice.step;
    // Sorted, so ties on shared edges resolve the same way every run (HashMap order is random).
    let mut keys: Vec<(i32, i32)> = lattice.tips.keys().copied().collect();
    keys.sort_unstable();
    for (i, j) in keys {
        for tri in [
            [(i, j), (i + 1, j), (i, j + 1)],
            [(i + 1, j), (i + 1, j + 1), (i, j + 1)],
        ] {
            let (Some(p0), Some(p1), Some(p2)) = (
                lattice.tips.get(&tri[0]),
                lattice.tips.get(&tri[1]),
                lattice.tips.get(&tri[2]),
            ) else {
                continue;
            };
            let (e0, e1) = (*p1 - *p0, *p2 - *p0);
            let Some(nrm) = e0.cross(e1).try_normalize() else {
                continue;
            };
            let (d00, d01, d11) = (e0.dot(e0), e0.dot(e1), e1.dot(e1));
            let den = d00 * d11 - d01 * d01;
            if den <= 0.0 {
                continue;
            }
            let margin = Vec3::splat(0.5 * l);
            let lo = p0.min(*p1).min(*p2) - margin;
            let hi = p0.max(*p1).max(*p2) + margin;
            let t = tri.map(|(a, b)| pattern.texture_of(a, b));
            vgrid.for_each_in_box(lo, hi, |v| {
                let v = v as usize;
                if !eligible[v] {
                    return;
                }
                let x = vertices[v] - *p0;
                if x.dot(nrm).abs() > 0.5 * l {
                    return;
                }
                let (d20, d21) = (x.dot(e0), x.dot(e1));
                let b1 = (d11 * d20 - d01 * d21) / den;
                let b2 = (d00 * d21 - d01 * d20) / den;
                let b0 = 1.0 - b1 - b2;
                let score = b0.min(b1).min(b2);
                if score >= -1e-3 && score > best[v] {
                    best[v] = score;
                    tex[v] = Some(t[0] * b0 as f64 + t[1] * b1 as f64 + t[2] * b2 as f64);
                }
            });
        }
    }
    tex
}
