//! A bounding volume hierarchy over triangles: binned SAH build, flat
//! node array, closest-hit and any-hit traversal.
//!
//! Our own rather than a crate: `obvhs` (the fastest maintained one) needs
//! glam ≥ 0.33 while the workspace pins 0.30, so every vertex would cross
//! two glam versions, and `bvh` pulls in nalgebra. A binned-SAH BVH2 over
//! one frame's few hundred thousand triangles builds in tens of
//! milliseconds and traces millions of rays per second per core, which is
//! what a frame needs.

use glam::Vec3;

/// Triangles in a leaf at most (SAH may stop earlier).
const MAX_LEAF: usize = 4;
/// Centroid bins per axis for the SAH sweep.
const BINS: usize = 12;
/// Relative cost of one node visit against one triangle test.
const TRAVERSAL_COST: f32 = 1.0;

#[derive(Clone, Copy, Debug)]
struct Aabb {
    min: Vec3,
    max: Vec3,
}

impl Aabb {
    const EMPTY: Aabb = Aabb {
        min: Vec3::splat(f32::INFINITY),
        max: Vec3::splat(f32::NEG_INFINITY),
    };
    fn grow(&mut self, p: Vec3) {
        self.min = self.min.min(p);
        self.max = self.max.max(p);
    }
    fn merge(&mut self, b: &Aabb) {
        self.min = self.min.min(b.min);
        self.max = self.max.max(b.max);
    }
    fn area(&self) -> f32 {
        let d = self.max - self.min;
        if d.x < 0.0 {
            return 0.0;
        }
        2.0 * (d.x * d.y + d.y * d.z + d.z * d.x)
    }
}

/// One node: a box and either two children (`count == 0`: the left child
/// follows it, the right child is at `first`) or `count` triangles from `first`.
#[derive(Clone, Copy, Debug)]
struct BvhNode {
    min: Vec3,
    first: u32,
    max: Vec3,
    count: u32,
}

/// A triangle stored for intersection: a vertex and two edges.
#[derive(Clone, Copy, Debug)]
struct Tri {
    v0: Vec3,
    e1: Vec3,
    e2: Vec3,
}

/// Where a ray hit a triangle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray direction.
    pub t: f32,
    /// Barycentric coordinate of vertex 1.
    pub u: f32,
    /// Barycentric coordinate of vertex 2.
    pub v: f32,
    /// Index of the triangle in the input order.
    pub triangle: u32,
}

/// A BVH over a triangle list.
pub struct Bvh {
    nodes: Vec<BvhNode>,
    tris: Vec<Tri>,
    /// Input index of each stored triangle.
    ids: Vec<u32>,
}

impl Bvh {
    /// Builds over `triangles` (indices into `vertices`). Degenerate
    /// triangles are kept (they are never hit). Indices must be in range.
    pub fn build(vertices: &[Vec3], triangles: &[[u32; 3]]) -> Bvh {
        let n = triangles.len();
        let mut bounds = Vec::with_capacity(n);
        let mut centroids = Vec::with_capacity(n);
        for t in triangles {
            let [a, b, c] = t.map(|i| vertices[i as usize]);
            let mut bb = Aabb::EMPTY;
            bb.grow(a);
            bb.grow(b);
            bb.grow(c);
            bounds.push(bb);
            centroids.push((a + b + c) / 3.0);
        }
        let mut order: Vec<u32> = (0..n as u32).collect();
        let nodes = if n == 0 {
            vec![BvhNode {
                min: Vec3::splat(f32::INFINITY),
                first: 0,
                max: Vec3::splat(f32::NEG_INFINITY),
                count: 0,
            }]
        } else {
            build_parallel(&mut order, 0, &bounds, &centroids)
        };
        let tris = order
            .iter()
            .map(|&i| {
                let [a, b, c] = triangles[i as usize].map(|k| vertices[k as usize]);
                Tri {
                    v0: a,
                    e1: b - a,
                    e2: c - a,
                }
            })
            .collect();
        Bvh {
            nodes,
            tris,
            ids: order,
        }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// True when it holds no triangle.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
    }

    /// The closest hit with `t` in `(t_min, t_max)` of the ray `o + t d`.
    pub fn closest(&self, o: Vec3, d: Vec3, t_min: f32, t_max: f32) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut t_best = t_max;
        self.traverse(o, d, t_min, &mut t_best, |triangle, t, u, v| {
            best = Some(Hit { t, u, v, triangle });
            false
        });
        best
    }

    /// Whether anything is hit with `t` in `(t_min, t_max)` (shadow rays).
    pub fn occluded(&self, o: Vec3, d: Vec3, t_min: f32, t_max: f32) -> bool {
        let mut hit = false;
        let mut t = t_max;
        self.traverse(o, d, t_min, &mut t, |_, _, _, _| {
            hit = true;
            true
        });
        hit
    }

    /// Visits triangles hit closer than `*t_max`; `on_hit` returns true to stop.
    fn traverse(
        &self,
        o: Vec3,
        d: Vec3,
        t_min: f32,
        t_max: &mut f32,
        mut on_hit: impl FnMut(u32, f32, f32, f32) -> bool,
    ) {
        if self.tris.is_empty() {
            return;
        }
        let inv = Vec3::ONE / d;
        let mut stack = [0u32; 64];
        let mut sp = 0usize;
        let mut ni = 0usize;
        if slab(&self.nodes[0], o, inv, t_min, *t_max).is_none() {
            return;
        }
        loop {
            let node = &self.nodes[ni];
            if node.count > 0 {
                let first = node.first as usize;
                for k in first..first + node.count as usize {
                    if let Some((t, u, v)) = intersect(&self.tris[k], o, d, t_min, *t_max) {
                        *t_max = t;
                        if on_hit(self.ids[k], t, u, v) {
                            return;
                        }
                    }
                }
            } else {
                let (l, r) = (ni + 1, node.first as usize);
                let tl = slab(&self.nodes[l], o, inv, t_min, *t_max);
                let tr = slab(&self.nodes[r], o, inv, t_min, *t_max);
                match (tl, tr) {
                    (Some(a), Some(b)) => {
                        let (near, far) = if a <= b { (l, r) } else { (r, l) };
                        if sp < stack.len() {
                            stack[sp] = far as u32;
                            sp += 1;
                        }
                        ni = near;
                        continue;
                    }
                    (Some(_), None) => {
                        ni = l;
                        continue;
                    }
                    (None, Some(_)) => {
                        ni = r;
                        continue;
                    }
                    (None, None) => {}
                }
            }
            if sp == 0 {
                return;
            }
            sp -= 1;
            ni = stack[sp] as usize;
        }
    }
}

/// Ranges at least this long build their two halves in parallel.
const PARALLEL_MIN: usize = 16_384;

/// Builds the subtree over `order` (triangles `offset..offset + len` of the
/// final order) into a new node list, splitting large ranges across threads.
/// The result does not depend on the thread count: the same splits are made.
fn build_parallel(
    order: &mut [u32],
    offset: usize,
    bounds: &[Aabb],
    centroids: &[Vec3],
) -> Vec<BvhNode> {
    if order.len() < PARALLEL_MIN {
        let mut nodes = Vec::with_capacity(2 * order.len() / MAX_LEAF + 1);
        build_serial(&mut nodes, order, offset, bounds, centroids);
        return nodes;
    }
    let (bb, mid) = split_range(order, bounds, centroids);
    let Some(mid) = mid else {
        return vec![leaf(bb, offset, order.len())];
    };
    let (lo, hi) = order.split_at_mut(mid);
    let (left, right) = rayon::join(
        || build_parallel(lo, offset, bounds, centroids),
        || build_parallel(hi, offset + mid, bounds, centroids),
    );
    let mut nodes = Vec::with_capacity(1 + left.len() + right.len());
    let shift = |n: BvhNode, by: usize| BvhNode {
        first: if n.count == 0 {
            n.first + by as u32
        } else {
            n.first
        },
        ..n
    };
    nodes.push(BvhNode {
        min: bb.min,
        first: (1 + left.len()) as u32,
        max: bb.max,
        count: 0,
    });
    let base = 1 + left.len();
    nodes.extend(left.into_iter().map(|n| shift(n, 1)));
    nodes.extend(right.into_iter().map(|n| shift(n, base)));
    nodes
}

/// Appends the subtree over `order` to `nodes` depth first.
fn build_serial(
    nodes: &mut Vec<BvhNode>,
    order: &mut [u32],
    offset: usize,
    bounds: &[Aabb],
    centroids: &[Vec3],
) {
    let (bb, mid) = split_range(order, bounds, centroids);
    let me = nodes.len();
    nodes.push(leaf(bb, offset, order.len()));
    if let Some(mid) = mid {
        let (lo, hi) = order.split_at_mut(mid);
        build_serial(nodes, lo, offset, bounds, centroids);
        nodes[me].count = 0;
        nodes[me].first = nodes.len() as u32;
        build_serial(nodes, hi, offset + mid, bounds, centroids);
    }
}

fn leaf(bb: Aabb, first: usize, count: usize) -> BvhNode {
    BvhNode {
        min: bb.min,
        first: first as u32,
        max: bb.max,
        count: count as u32,
    }
}

/// The bounds of a range and where to split it (reordering it so the left
/// part comes first), or `None` for a leaf.
fn split_range(order: &mut [u32], bounds: &[Aabb], centroids: &[Vec3]) -> (Aabb, Option<usize>) {
    let mut bb = Aabb::EMPTY;
    let mut cb = Aabb::EMPTY;
    for &i in order.iter() {
        bb.merge(&bounds[i as usize]);
        cb.grow(centroids[i as usize]);
    }
    let count = order.len();
    let split = if count <= 1 {
        None
    } else {
        sah_split(order, bounds, centroids, &cb, bb.area())
    };
    let mid = match split {
        Some((axis, pos)) => {
            let mut l = 0;
            for k in 0..count {
                if centroids[order[k] as usize][axis] < pos {
                    order.swap(l, k);
                    l += 1;
                }
            }
            (l > 0 && l < count).then_some(l)
        }
        None => None,
    };
    // A range too big for a leaf that SAH cannot split (coincident
    // centroids) is halved as it stands.
    let mid = mid.or((count > MAX_LEAF).then_some(count / 2));
    (bb, mid)
}

/// Entry distance of the ray into the node's box, if it enters before `t_max`.
#[inline]
fn slab(n: &BvhNode, o: Vec3, inv: Vec3, t_min: f32, t_max: f32) -> Option<f32> {
    let t0 = (n.min - o) * inv;
    let t1 = (n.max - o) * inv;
    let lo = t0.min(t1).max_element().max(t_min);
    let hi = t0.max(t1).min_element().min(t_max);
    (lo <= hi).then_some(lo)
}

/// Möller–Trumbore ray/triangle test, both faces.
#[inline]
fn intersect(tri: &Tri, o: Vec3, d: Vec3, t_min: f32, t_max: f32) -> Option<(f32, f32, f32)> {
    let p = d.cross(tri.e2);
    let det = tri.e1.dot(p);
    if det.abs() < 1e-20 {
        return None;
    }
    let inv_det = 1.0 / det;
    let s = o - tri.v0;
    let u = s.dot(p) * inv_det;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let q = s.cross(tri.e1);
    let v = d.dot(q) * inv_det;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = tri.e2.dot(q) * inv_det;
    (t > t_min && t < t_max).then_some((t, u, v))
}

/// The best binned-SAH split (axis, centroid position) of a range, or
/// `None` when a leaf is cheaper.
#[allow(clippy::needless_range_loop)] // `axis` indexes vectors, not a slice
fn sah_split(
    items: &[u32],
    bounds: &[Aabb],
    centroids: &[Vec3],
    cb: &Aabb,
    parent_area: f32,
) -> Option<(usize, f32)> {
    let leaf_cost = items.len() as f32;
    let mut best: Option<(f32, usize, f32)> = None;
    for axis in 0..3 {
        let (lo, hi) = (cb.min[axis], cb.max[axis]);
        if hi - lo <= 1e-12 * (1.0 + lo.abs()) {
            continue;
        }
        let scale = BINS as f32 / (hi - lo);
        let mut bin_box = [Aabb::EMPTY; BINS];
        let mut bin_n = [0usize; BINS];
        for &i in items {
            let b = (((centroids[i as usize][axis] - lo) * scale) as usize).min(BINS - 1);
            bin_box[b].merge(&bounds[i as usize]);
            bin_n[b] += 1;
        }
        // Sweep from the right for the suffix areas, then from the left.
        let mut right_area = [0.0f32; BINS];
        let mut right_n = [0usize; BINS];
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for b in (1..BINS).rev() {
            acc.merge(&bin_box[b]);
            cnt += bin_n[b];
            right_area[b] = acc.area();
            right_n[b] = cnt;
        }
        let mut acc = Aabb::EMPTY;
        let mut cnt = 0;
        for b in 0..BINS - 1 {
            acc.merge(&bin_box[b]);
            cnt += bin_n[b];
            if cnt == 0 || right_n[b + 1] == 0 {
                continue;
            }
            let cost = TRAVERSAL_COST
                + (acc.area() * cnt as f32 + right_area[b + 1] * right_n[b + 1] as f32)
                    / parent_area.max(1e-30);
            if best.is_none_or(|(c, _, _)| cost < c) {
                best = Some((cost, axis, lo + (b + 1) as f32 / scale));
            }
        }
    }
    match best {
        Some((cost, axis, pos)) if cost < leaf_cost || items.len() > MAX_LEAF => Some((axis, pos)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A random soup of small triangles, deterministic.
    fn soup(n: usize) -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let mut s = 12345u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        };
        let mut v = Vec::new();
        let mut t = Vec::new();
        for i in 0..n {
            let c = Vec3::new(r(), r(), r()) * 10.0;
            for _ in 0..3 {
                v.push(c + Vec3::new(r(), r(), r()) - 0.5);
            }
            let k = 3 * i as u32;
            t.push([k, k + 1, k + 2]);
        }
        (v, t)
    }

    #[test]
    fn closest_hit_matches_brute_force() {
        // Large enough that the top levels are built in parallel.
        let (v, t) = soup(3 * PARALLEL_MIN);
        let bvh = Bvh::build(&v, &t);
        let mut s = 99u64;
        let mut r = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32) / (1u64 << 24) as f32
        };
        let mut hits = 0;
        for _ in 0..300 {
            let o = Vec3::new(r(), r(), r()) * 14.0 - 2.0;
            let d = (Vec3::new(r(), r(), r()) - 0.5).normalize();
            let brute = t
                .iter()
                .enumerate()
                .filter_map(|(i, tri)| {
                    let [a, b, c] = tri.map(|k| v[k as usize]);
                    let tr = Tri {
                        v0: a,
                        e1: b - a,
                        e2: c - a,
                    };
                    intersect(&tr, o, d, 1e-4, f32::INFINITY).map(|h| (h.0, i as u32))
                })
                .min_by(|a, b| a.0.total_cmp(&b.0));
            let got = bvh.closest(o, d, 1e-4, f32::INFINITY);
            assert_eq!(got.map(|h| h.triangle), brute.map(|b| b.1));
            assert_eq!(bvh.occluded(o, d, 1e-4, f32::INFINITY), brute.is_some());
            hits += brute.is_some() as usize;
        }
        assert!(hits > 50, "the test rays must hit something ({hits})");
    }

    #[test]
    fn empty_bvh_hits_nothing() {
        let bvh = Bvh::build(&[], &[]);
        assert!(bvh.is_empty());
        assert!(bvh.closest(Vec3::ZERO, Vec3::Z, 0.0, 1e9).is_none());
        assert!(!bvh.occluded(Vec3::ZERO, Vec3::Z, 0.0, 1e9));
    }
}
