//! Marching cubes over the sparse grid, with a case table derived at start-up
//! from one rule instead of typed in: on each cube face, every run of inside
//! corners is cut off by its own segment ("separate the insides", which also
//! settles the ambiguous faces). Two cubes sharing a face see the same corner
//! signs and so draw the same segments there, traversed in opposite
//! directions; chaining a cube's segments gives closed polygons. Hence the
//! mesh is closed, every edge has exactly two triangles, and the triangles
//! are consistently oriented (counter-clockwise seen from outside the fluid).
//!
//! Vertices sit on grid edges, identified by (grid vertex, axis); cubes that
//! share an edge compute bit-identical positions, which are merged by sorting.

use std::sync::OnceLock;

use glam::{IVec3, Vec3};
use rayon::prelude::*;

use super::grid::{BLOCK, DensityGrid};
use ferroflow_engine::stream::Mesh;

/// Corner `c` of the unit cube: bit 0 = x, bit 1 = y, bit 2 = z.
fn corner(c: usize) -> IVec3 {
    IVec3::new((c & 1) as i32, ((c >> 1) & 1) as i32, ((c >> 2) & 1) as i32)
}

/// The 12 cube edges as (lower corner, axis).
fn edges() -> [(usize, usize); 12] {
    let mut out = [(0, 0); 12];
    let mut n = 0;
    for axis in 0..3 {
        for c in 0..8 {
            if c & (1 << axis) == 0 {
                out[n] = (c, axis);
                n += 1;
            }
        }
    }
    out
}

fn edge_between(a: usize, b: usize) -> usize {
    let (lo, hi) = (a.min(b), a.max(b));
    let axis = (hi ^ lo).trailing_zeros() as usize;
    edges()
        .iter()
        .position(|&e| e == (lo, axis))
        .expect("corners share an edge")
}

/// The triangles of each of the 256 cases, as cube edge indices.
pub fn case_table() -> &'static [Vec<[u8; 3]>; 256] {
    static TABLE: OnceLock<[Vec<[u8; 3]>; 256]> = OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(case_triangles))
}

fn case_triangles(mask: usize) -> Vec<[u8; 3]> {
    let inside = |c: usize| mask & (1 << c) != 0;
    // next[e] = the crossing edge that follows e on its polygon.
    let mut next = [usize::MAX; 12];
    for axis in 0..3 {
        let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
        for side in 0..2 {
            // Face corners counter-clockwise seen from outside the cube.
            let mut ring: Vec<usize> = [(0, 0), (1, 0), (1, 1), (0, 1)]
                .iter()
                .map(|&(a, b)| (side << axis) | (a << u) | (b << v))
                .collect();
            if side == 0 {
                ring.reverse();
            }
            for i in 0..4 {
                // An entry: outside -> inside walking around the face.
                if !inside(ring[i]) && inside(ring[(i + 1) % 4]) {
                    let mut k = (i + 1) % 4;
                    while inside(ring[(k + 1) % 4]) {
                        k = (k + 1) % 4;
                    }
                    let entry = edge_between(ring[i], ring[(i + 1) % 4]);
                    let exit = edge_between(ring[k], ring[(k + 1) % 4]);
                    next[entry] = exit;
                }
            }
        }
    }
    let mut seen = [false; 12];
    let mut tris = Vec::new();
    for start in 0..12 {
        if next[start] == usize::MAX || seen[start] {
            continue;
        }
        let mut poly = Vec::new();
        let mut e = start;
        while !seen[e] {
            seen[e] = true;
            poly.push(e as u8);
            e = next[e];
        }
        // The walk runs counter-clockwise seen from outside the fluid.
        for i in 1..poly.len() - 1 {
            tris.push([poly[0], poly[i], poly[i + 1]]);
        }
    }
    tris
}

/// Key of the grid edge from vertex `v` along `axis` (20 bits per coordinate).
fn edge_key(v: IVec3, axis: usize) -> u64 {
    const OFF: i64 = 1 << 19;
    (((v.z as i64 + OFF) as u64) << 42)
        | (((v.y as i64 + OFF) as u64) << 22)
        | (((v.x as i64 + OFF) as u64) << 2)
        | axis as u64
}

/// Extracts the surface `φ = iso` of `grid` as a closed triangle mesh with
/// area-weighted vertex normals pointing out of the fluid (towards lower φ).
/// Cells whose value equals `iso` exactly count as outside.
pub fn triangulate(grid: &DensityGrid, iso: f32) -> Mesh {
    const N: usize = BLOCK as usize + 1;
    let table = case_table();
    let cube_edges = edges();
    let cell = grid.cell;
    let blocks = grid.blocks_to_mesh();
    // Per block: triangles as edge keys and the vertex of each referenced edge.
    let parts: Vec<(Vec<[u64; 3]>, Vec<(u64, Vec3)>)> = blocks
        .par_iter()
        .map(|&key| {
            let mut tris = Vec::new();
            let mut verts = Vec::new();
            let Some(vals) = grid.cell_values(key) else {
                return (tris, verts);
            };
            let base = key * BLOCK;
            let at = |p: IVec3| vals[p.x as usize + N * (p.y as usize + N * p.z as usize)];
            for z in 0..BLOCK {
                for y in 0..BLOCK {
                    for x in 0..BLOCK {
                        let o = IVec3::new(x, y, z);
                        let mut mask = 0usize;
                        let mut cv = [0.0f32; 8];
                        for (c, v) in cv.iter_mut().enumerate() {
                            *v = at(o + corner(c));
                            if *v > iso {
                                mask |= 1 << c;
                            }
                        }
                        if mask == 0 || mask == 255 {
                            continue;
                        }
                        for t in &table[mask] {
                            let mut tri = [0u64; 3];
                            for (slot, &e) in tri.iter_mut().zip(t.iter()) {
                                let (c, axis) = cube_edges[e as usize];
                                let (va, vb) = (cv[c], cv[c | (1 << axis)]);
                                let s = ((iso - va) / (vb - va)).clamp(1e-4, 1.0 - 1e-4);
                                let g = base + o + corner(c);
                                let k = edge_key(g, axis);
                                let mut p = g.as_vec3();
                                p[axis] += s;
                                *slot = k;
                                verts.push((k, p * cell));
                            }
                            tris.push(tri);
                        }
                    }
                }
            }
            (tris, verts)
        })
        .collect();
    let mut verts: Vec<(u64, Vec3)> = Vec::with_capacity(parts.iter().map(|p| p.1.len()).sum());
    for p in &parts {
        verts.extend_from_slice(&p.1);
    }
    verts.par_sort_unstable_by_key(|v| v.0);
    verts.dedup_by_key(|v| v.0);
    let keys: Vec<u64> = verts.iter().map(|v| v.0).collect();
    let triangles: Vec<[u32; 3]> = parts
        .par_iter()
        .flat_map_iter(|p| {
            p.0.iter().map(|t| {
                t.map(|k| {
                    keys.binary_search(&k)
                        .expect("every triangle corner has a vertex") as u32
                })
            })
        })
        .collect();
    let vertices: Vec<Vec3> = verts.iter().map(|v| v.1).collect();
    let normals = vertex_normals(&vertices, &triangles);
    Mesh {
        vertices,
        normals,
        triangles,
    }
}

/// Area-weighted vertex normals (unit; +z where a vertex's triangles have no area).
pub fn vertex_normals(vertices: &[Vec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let mut acc = vec![Vec3::ZERO; vertices.len()];
    for t in triangles {
        let [a, b, c] = t.map(|i| vertices[i as usize]);
        let n = (b - a).cross(c - a); // |n| = 2 × area
        for &i in t {
            acc[i as usize] += n;
        }
    }
    acc.into_iter()
        .map(|n| n.try_normalize().unwrap_or(Vec3::Z))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every case: the triangles' summed area vector points from the inside
    /// corners towards the outside ones (with vertices at edge midpoints).
    #[test]
    fn case_table_orients_triangles_away_from_inside_corners() {
        let e = edges();
        let mid = |k: u8| {
            let (c, axis) = e[k as usize];
            let mut p = corner(c).as_vec3();
            p[axis] += 0.5;
            p
        };
        for mask in 1..255usize {
            let tris = &case_table()[mask];
            assert!(!tris.is_empty(), "case {mask} has no triangles");
            let area: Vec3 = tris
                .iter()
                .map(|t| {
                    let [a, b, c] = t.map(mid);
                    (b - a).cross(c - a)
                })
                .sum();
            let centroid = |inside: bool| {
                let cs: Vec<Vec3> = (0..8)
                    .filter(|&c| (mask & (1 << c) != 0) == inside)
                    .map(|c| corner(c).as_vec3())
                    .collect();
                cs.iter().sum::<Vec3>() / cs.len() as f32
            };
            let d = centroid(false) - centroid(true);
            if d.length() > 1e-6 {
                assert!(area.dot(d) > 0.0, "case {mask:08b}: triangles face inward");
            }
        }
        // Single corner: one triangle; complement: one triangle facing the other way.
        assert_eq!(case_table()[1].len(), 1);
        assert_eq!(case_table()[254].len(), 1);
    }
}
