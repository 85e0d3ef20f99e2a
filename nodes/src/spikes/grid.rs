//! Uniform hash grids over points and triangles: neighbour queries for the
//! particle sampling, vertex look-ups of the tip triangles and ray casts.

use std::collections::HashMap;

use glam::{IVec3, Vec3};

/// A fast, deterministic hasher for integer keys (the FxHash mixing step):
/// the grids and refinement hash millions of small keys per frame, where
/// SipHash's flooding resistance buys nothing.
#[derive(Clone, Copy, Default)]
pub struct FxHasher(u64);

impl std::hash::Hasher for FxHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_u32(&mut self, i: u32) {
        self.write_u64(i as u64);
    }
    fn write_i32(&mut self, i: i32) {
        self.write_u64(i as u32 as u64);
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_usize(&mut self, i: usize) {
        self.write_u64(i as u64);
    }
}

/// `HashMap` with [`FxHasher`].
pub type FxHashMap<K, V> = HashMap<K, V, std::hash::BuildHasherDefault<FxHasher>>;

/// Points bucketed in a dense grid of cubic cells (counting sort).
pub struct PointGrid {
    cell: f32,
    lo: Vec3,
    dims: IVec3,
    starts: Vec<u32>,
    order: Vec<u32>,
}

fn key(p: Vec3, cell: f32) -> IVec3 {
    (p / cell).floor().as_ivec3()
}

/// Most cells a dense grid allocates; beyond this the cells grow.
const MAX_CELLS: f32 = 4.0e6;

impl PointGrid {
    /// Buckets `points` into cells of side `cell` (m, > 0; larger if the
    /// points spread over more than a few million such cells).
    pub fn new(points: &[Vec3], cell: f32) -> PointGrid {
        let (lo, hi) = points
            .iter()
            .fold((Vec3::MAX, Vec3::MIN), |(a, b), p| (a.min(*p), b.max(*p)));
        let (lo, hi) = if points.is_empty() {
            (Vec3::ZERO, Vec3::ZERO)
        } else {
            (lo, hi)
        };
        let mut cell = if cell > 0.0 && cell.is_finite() {
            cell
        } else {
            1.0
        };
        let ext = (hi - lo).max(Vec3::splat(1e-9));
        let count = |c: f32| ((ext / c).floor() + Vec3::ONE).element_product();
        while count(cell) > MAX_CELLS {
            cell *= 1.5;
        }
        let dims = ((ext / cell).floor() + Vec3::ONE).as_ivec3();
        let n = (dims.x * dims.y * dims.z) as usize;
        let index = |p: Vec3| -> usize {
            let c = ((p - lo) / cell)
                .floor()
                .as_ivec3()
                .clamp(IVec3::ZERO, dims - IVec3::ONE);
            ((c.z * dims.y + c.y) * dims.x + c.x) as usize
        };
        let mut starts = vec![0u32; n + 1];
        let keys: Vec<usize> = points.iter().map(|p| index(*p)).collect();
        for &k in &keys {
            starts[k + 1] += 1;
        }
        for i in 0..n {
            starts[i + 1] += starts[i];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; points.len()];
        for (i, &k) in keys.iter().enumerate() {
            order[fill[k] as usize] = i as u32;
            fill[k] += 1;
        }
        PointGrid {
            cell,
            lo,
            dims,
            starts,
            order,
        }
    }

    /// Calls `f(index)` for every point in the cells overlapping the box [lo, hi].
    pub fn for_each_in_box(&self, lo: Vec3, hi: Vec3, mut f: impl FnMut(u32)) {
        let a = ((lo - self.lo) / self.cell)
            .floor()
            .as_ivec3()
            .max(IVec3::ZERO);
        let b = ((hi - self.lo) / self.cell)
            .floor()
            .as_ivec3()
            .min(self.dims - IVec3::ONE);
        for z in a.z..=b.z {
            for y in a.y..=b.y {
                let row = ((z * self.dims.y + y) * self.dims.x) as usize;
                if a.x > b.x {
                    continue;
                }
                let (s, e) = (
                    self.starts[row + a.x as usize],
                    self.starts[row + b.x as usize + 1],
                );
                for &i in &self.order[s as usize..e as usize] {
                    f(i);
                }
            }
        }
    }

    /// Calls `f(index)` for every point in the cells overlapping the ball (c, r).
    pub fn for_each_near(&self, c: Vec3, r: f32, f: impl FnMut(u32)) {
        self.for_each_in_box(c - Vec3::splat(r), c + Vec3::splat(r), f);
    }
}

/// Triangles bucketed by their bounding boxes, for ray casts.
pub struct TriangleGrid {
    cell: f32,
    cells: FxHashMap<IVec3, Vec<u32>>,
}

/// A ray's hit: parameter t along the (unit) direction, triangle, barycentrics of vertices 1 and 2.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    /// Signed distance along the direction, m.
    pub t: f32,
    /// Triangle index.
    pub tri: u32,
    /// Barycentric weights (w0, w1, w2).
    pub bary: Vec3,
}

impl TriangleGrid {
    /// Buckets the triangles whose `keep` is true. The cell is the mean edge length × 2.
    pub fn new(vertices: &[Vec3], triangles: &[[u32; 3]], keep: &[bool]) -> TriangleGrid {
        let mut sum = 0.0f64;
        let mut n = 0usize;
        for t in triangles {
            for e in 0..3 {
                sum += vertices[t[e] as usize].distance(vertices[t[(e + 1) % 3] as usize]) as f64;
                n += 1;
            }
        }
        let cell = if n > 0 {
            (2.0 * sum / n as f64) as f32
        } else {
            1.0
        };
        let cell = if cell > 0.0 && cell.is_finite() {
            cell
        } else {
            1.0
        };
        let mut cells: FxHashMap<IVec3, Vec<u32>> = FxHashMap::default();
        for (i, t) in triangles.iter().enumerate() {
            if !keep[i] {
                continue;
            }
            let p = t.map(|v| vertices[v as usize]);
            let lo = key(p[0].min(p[1]).min(p[2]), cell);
            let hi = key(p[0].max(p[1]).max(p[2]), cell);
            for z in lo.z..=hi.z {
                for y in lo.y..=hi.y {
                    for x in lo.x..=hi.x {
                        cells.entry(IVec3::new(x, y, z)).or_default().push(i as u32);
                    }
                }
            }
        }
        TriangleGrid { cell, cells }
    }

    /// Cell side, m.
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// Nearest hit (smallest |t|) of the line `o + t d` (d unit) with |t| ≤ `tmax`,
    /// over the bucketed triangles. Walks the cells the segment crosses
    /// (3D-DDA, Amanatides & Woo): a hit lies in its triangle's bounding box,
    /// so it is in one of the cells the triangle is bucketed in and the segment crosses.
    pub fn cast_line(
        &self,
        vertices: &[Vec3],
        triangles: &[[u32; 3]],
        o: Vec3,
        d: Vec3,
        tmax: f32,
    ) -> Option<Hit> {
        let start = o - d * tmax;
        let len = 2.0 * tmax;
        let mut c = key(start, self.cell);
        let step = IVec3::new(
            d.x.signum() as i32,
            d.y.signum() as i32,
            d.z.signum() as i32,
        );
        let mut next = Vec3::ZERO;
        let mut delta = Vec3::ZERO;
        for a in 0..3 {
            if d[a].abs() < 1e-12 {
                next[a] = f32::INFINITY;
                delta[a] = f32::INFINITY;
            } else {
                let boundary = (c[a] + if d[a] > 0.0 { 1 } else { 0 }) as f32 * self.cell;
                next[a] = (boundary - start[a]) / d[a];
                delta[a] = self.cell / d[a].abs();
            }
        }
        let mut seen: Vec<u32> = Vec::new();
        let mut best: Option<Hit> = None;
        let mut t = 0.0f32;
        let mut visited = 0;
        while t <= len && visited < 1_000_000 {
            visited += 1;
            if let Some(list) = self.cells.get(&c) {
                for &ti in list {
                    if seen.contains(&ti) {
                        continue;
                    }
                    seen.push(ti);
                    let p = triangles[ti as usize].map(|v| vertices[v as usize]);
                    if let Some((tt, b)) = intersect_line(o, d, p)
                        && tt.abs() <= tmax
                        && best.is_none_or(|h| tt.abs() < h.t.abs())
                    {
                        best = Some(Hit {
                            t: tt,
                            tri: ti,
                            bary: b,
                        });
                    }
                }
            }
            // Step into the neighbouring cell whose boundary comes first.
            let a = if next.x <= next.y && next.x <= next.z {
                0
            } else if next.y <= next.z {
                1
            } else {
                2
            };
            t = next[a];
            next[a] += delta[a];
            c[a] += step[a];
        }
        best
    }
}

/// Möller–Trumbore for a line (both directions): (t, barycentrics).
fn intersect_line(o: Vec3, d: Vec3, t: [Vec3; 3]) -> Option<(f32, Vec3)> {
    let e1 = t[1] - t[0];
    let e2 = t[2] - t[0];
    let p = d.cross(e2);
    let det = e1.dot(p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv = 1.0 / det;
    let s = o - t[0];
    let u = s.dot(p) * inv;
    let eps = 1e-5;
    if !(-eps..=1.0 + eps).contains(&u) {
        return None;
    }
    let q = s.cross(e1);
    let v = d.dot(q) * inv;
    if v < -eps || u + v > 1.0 + eps {
        return None;
    }
    Some((e2.dot(q) * inv, Vec3::new(1.0 - u - v, u, v)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spikes::scene::box_mesh;

    #[test]
    fn line_casts_find_the_nearest_crossing_like_brute_force() {
        let m = box_mesh(Vec3::ZERO, Vec3::new(0.05, 0.04, 0.01), 0.0017);
        let keep = vec![true; m.triangles.len()];
        let g = TriangleGrid::new(&m.vertices, &m.triangles, &keep);
        let mut seed = 12345u32;
        let mut rnd = || {
            seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            (seed >> 8) as f32 / (1u32 << 24) as f32
        };
        for _ in 0..300 {
            let o = Vec3::new(
                rnd() * 0.07 - 0.01,
                rnd() * 0.06 - 0.01,
                rnd() * 0.03 - 0.01,
            );
            let d = Vec3::new(rnd() - 0.5, rnd() - 0.5, rnd() - 0.5).normalize();
            let tmax = 0.005 + 0.05 * rnd();
            let brute = m
                .triangles
                .iter()
                .filter_map(|t| intersect_line(o, d, t.map(|v| m.vertices[v as usize])))
                .map(|(t, _)| t)
                .filter(|t| t.abs() <= tmax)
                .fold(None, |b: Option<f32>, t| {
                    Some(b.map_or(t, |b| if t.abs() < b.abs() { t } else { b }))
                });
            let hit = g
                .cast_line(&m.vertices, &m.triangles, o, d, tmax)
                .map(|h| h.t);
            match (brute, hit) {
                (None, None) => {}
                (Some(b), Some(h)) => assert!((b.abs() - h.abs()).abs() < 1e-6, "{b} vs {h}"),
                other => panic!(
                    "from {o} along {d}: brute force {:?}, grid {:?}",
                    other.0, other.1
                ),
            }
        }
    }
}
