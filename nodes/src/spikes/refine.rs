//! Mesh refinement where the spikes go (issue 7, item 8): every edge of the
//! region longer than the target is split at its midpoint, and each triangle
//! is cut conformingly by the number of its split edges (1 → 2, 2 → 3,
//! 3 → 4 "red" triangles). Passes repeat until the region's edges are short
//! enough. Midpoint splits keep the surface's geometry exactly (the new
//! triangles are coplanar with their parent), so the enclosed volume does
//! not change; attributes of new vertices are the mean of their two parents.

use glam::Vec3;

use super::grid::FxHashMap;

/// Result of a refinement.
#[derive(Debug, Default)]
pub struct Refinement {
    /// Parents (a, b) of each new vertex, in order: new vertex `n0 + i` is the midpoint of `parents[i]`.
    pub parents: Vec<(u32, u32)>,
    /// Passes made.
    pub passes: usize,
    /// True when `max_vertices` stopped the refinement before the target was met.
    pub capped: bool,
}

/// Splits edges longer than `target` (m) of the triangles whose `region`
/// flag is set, in place. Stops at `max_vertices` vertices.
pub fn refine(
    vertices: &mut Vec<Vec3>,
    triangles: &mut Vec<[u32; 3]>,
    region: &mut Vec<bool>,
    target: f32,
    max_vertices: usize,
) -> Refinement {
    let mut out = Refinement::default();
    let t2 = target * target;
    for _ in 0..16 {
        let mut mids: FxHashMap<(u32, u32), u32> = FxHashMap::default();
        let mut new_parents = Vec::new();
        let n0 = vertices.len() as u32;
        for (t, &inside) in triangles.iter().zip(region.iter()) {
            if !inside {
                continue;
            }
            for e in 0..3 {
                let (a, b) = (t[e], t[(e + 1) % 3]);
                let k = (a.min(b), a.max(b));
                if vertices[a as usize].distance_squared(vertices[b as usize]) > t2
                    && !mids.contains_key(&k)
                {
                    mids.insert(k, n0 + new_parents.len() as u32);
                    new_parents.push(k);
                }
            }
        }
        if new_parents.is_empty() {
            break;
        }
        if vertices.len() + new_parents.len() > max_vertices {
            out.capped = true;
            break;
        }
        out.passes += 1;
        for &(a, b) in &new_parents {
            vertices.push(0.5 * (vertices[a as usize] + vertices[b as usize]));
        }
        out.parents.extend_from_slice(&new_parents);
        let mid = |a: u32, b: u32| mids.get(&(a.min(b), a.max(b))).copied();
        let mut tris = Vec::with_capacity(triangles.len() * 2);
        let mut flags = Vec::with_capacity(triangles.len() * 2);
        for (t, &inside) in triangles.iter().zip(region.iter()) {
            let m = [mid(t[0], t[1]), mid(t[1], t[2]), mid(t[2], t[0])];
            let count = m.iter().filter(|x| x.is_some()).count();
            let before = tris.len();
            match count {
                0 => tris.push(*t),
                3 => {
                    let [a, b, c] = *t;
                    let [ab, bc, ca] = m.map(|x| x.unwrap());
                    tris.extend_from_slice(&[[a, ab, ca], [ab, b, bc], [ca, bc, c], [ab, bc, ca]]);
                }
                1 => {
                    // Rotate so the split edge is (v0, v1).
                    let r = m.iter().position(|x| x.is_some()).unwrap();
                    let (a, b, c) = (t[r], t[(r + 1) % 3], t[(r + 2) % 3]);
                    let mm = m[r].unwrap();
                    tris.extend_from_slice(&[[a, mm, c], [mm, b, c]]);
                }
                _ => {
                    // Rotate so the unsplit edge is (v2, v0).
                    let r = (m.iter().position(|x| x.is_none()).unwrap() + 1) % 3;
                    let (a, b, c) = (t[r], t[(r + 1) % 3], t[(r + 2) % 3]);
                    let (m1, m2) = (m[r].unwrap(), m[(r + 1) % 3].unwrap());
                    tris.push([m1, b, m2]);
                    let p = |i: u32| vertices[i as usize];
                    if p(a).distance_squared(p(m2)) <= p(m1).distance_squared(p(c)) {
                        tris.extend_from_slice(&[[a, m1, m2], [a, m2, c]]);
                    } else {
                        tris.extend_from_slice(&[[a, m1, c], [m1, m2, c]]);
                    }
                }
            }
            flags.resize(tris.len(), inside);
            debug_assert!(tris.len() > before);
        }
        *triangles = tris;
        *region = flags;
    }
    out
}

/// Extends a per-vertex attribute over the vertices a refinement added (mean of parents).
pub fn extend_attribute<T: Copy>(
    values: &mut Vec<T>,
    parents: &[(u32, u32)],
    mean: impl Fn(T, T) -> T,
) {
    for &(a, b) in parents {
        let v = mean(values[a as usize], values[b as usize]);
        values.push(v);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spikes::scene::box_mesh;
    use crate::spikes::volume::enclosed_volume;
    use glam::DVec3;
    use std::collections::HashMap;

    #[test]
    fn refinement_meets_the_target_inside_the_region_and_keeps_the_mesh_closed() {
        let mut m = box_mesh(Vec3::ZERO, Vec3::new(0.04, 0.04, 0.01), 0.004);
        let v0 = enclosed_volume(&m.vertices, &m.triangles, DVec3::ZERO);
        let mut region: Vec<bool> = m
            .triangles
            .iter()
            .map(|t| {
                t.iter()
                    .all(|&i| m.vertices[i as usize].z > 0.0099 && m.vertices[i as usize].x < 0.02)
            })
            .collect();
        let r = refine(
            &mut m.vertices,
            &mut m.triangles,
            &mut region,
            0.001,
            1_000_000,
        );
        assert!(!r.capped && r.passes >= 3);
        for (t, &inside) in m.triangles.iter().zip(&region) {
            if inside {
                for e in 0..3 {
                    let d = m.vertices[t[e] as usize].distance(m.vertices[t[(e + 1) % 3] as usize]);
                    assert!(d <= 0.001 + 1e-7, "edge {d}");
                }
            }
        }
        // Every edge is shared by exactly two triangles (closed, conforming), with opposite directions.
        let mut edges: HashMap<(u32, u32), i32> = HashMap::new();
        for t in &m.triangles {
            for e in 0..3 {
                *edges.entry((t[e], t[(e + 1) % 3])).or_default() += 1;
            }
        }
        for (&(a, b), &n) in &edges {
            assert_eq!(n, 1);
            assert_eq!(edges.get(&(b, a)), Some(&1), "edge {a}-{b} has no twin");
        }
        let v1 = enclosed_volume(&m.vertices, &m.triangles, DVec3::ZERO);
        assert!(((v1 - v0) / v0).abs() < 1e-6);
    }
}
