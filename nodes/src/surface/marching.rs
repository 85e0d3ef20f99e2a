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

/// One closed polygon of a case: the crossing edges it visits, in order
/// (counter-clockwise seen from outside the fluid).
#[derive(Clone, Debug, PartialEq)]
pub struct Polygon {
    /// Cube edge indices.
    pub edges: Vec<u8>,
    /// Triangulate around an added centre vertex instead of a fan: set when
    /// two non-consecutive vertices lie on one cube face (a polygon through an
    /// ambiguous face twice), where a fan diagonal could coincide with the
    /// neighbouring cube's and make an edge with four triangles.
    pub centre: bool,
}

impl Polygon {
    /// Triangles as polygon-local vertex positions; index `edges.len()` is the centre.
    pub fn triangles(&self) -> Vec<[usize; 3]> {
        let n = self.edges.len();
        if self.centre {
            (0..n).map(|i| [n, i, (i + 1) % n]).collect()
        } else {
            (1..n - 1).map(|i| [0, i, i + 1]).collect()
        }
    }
}

/// The polygons of each of the 256 cases.
pub fn case_table() -> &'static [Vec<Polygon>; 256] {
    static TABLE: OnceLock<[Vec<Polygon>; 256]> = OnceLock::new();
    TABLE.get_or_init(|| std::array::from_fn(case_polygons))
}

/// The faces (axis, side) a cube edge lies on.
fn faces_of_edge(e: usize) -> [(usize, usize); 2] {
    let (c, axis) = edges()[e];
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    [(u, (c >> u) & 1), (v, (c >> v) & 1)]
}

fn case_polygons(mask: usize) -> Vec<Polygon> {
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
    let mut polys = Vec::new();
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
        let n = poly.len();
        let centre = (0..n).any(|i| {
            (i + 2..n).any(|j| {
                (j + 1) % n != i && {
                    let (a, b) = (
                        faces_of_edge(poly[i] as usize),
                        faces_of_edge(poly[j] as usize),
                    );
                    a.iter().any(|f| b.contains(f))
                }
            })
        });
        polys.push(Polygon {
            edges: poly,
            centre,
        });
    }
    polys
}

/// Key of the grid edge from vertex `v` along `axis` (20 bits per coordinate;
/// axis 3 and the top two bits name polygon centres).
fn edge_key(v: IVec3, axis: usize) -> u64 {
    const OFF: i64 = 1 << 19;
    (((v.z as i64 + OFF) as u64) << 42)
        | (((v.y as i64 + OFF) as u64) << 22)
        | (((v.x as i64 + OFF) as u64) << 2)
        | axis as u64
}

/// One block's output: triangles as edge keys, and (key, position, normal)
/// of each vertex they use.
type BlockPart = (Vec<[u64; 3]>, Vec<(u64, Vec3, Vec3)>);

/// Extracts the surface `φ = iso` of `grid` as a closed triangle mesh with
/// area-weighted vertex normals pointing out of the fluid (towards lower φ).
/// Cells whose value equals `iso` exactly count as outside.
pub fn triangulate(grid: &DensityGrid, iso: f32) -> Mesh {
    const N: usize = DensityGrid::HALO_CUBE;
    let table = case_table();
    let cube_edges = edges();
    let cell = grid.cell;
    let blocks = grid.blocks_to_mesh();
    // Per block: triangles as edge keys and the vertex of each referenced edge.
    let parts: Vec<BlockPart> = blocks
        .par_iter()
        .map(|&key| {
            let mut tris = Vec::new();
            let mut verts = Vec::new();
            let Some(vals) = grid.cell_values(key) else {
                return (tris, verts);
            };
            let base = key * BLOCK;
            // p in cell-vertex coordinates 0..=8 (the cube has a halo of one).
            let at = |p: IVec3| {
                let q = p + IVec3::ONE;
                vals[q.x as usize + N * (q.y as usize + N * q.z as usize)]
            };
            // ∇φ at a grid vertex by central differences (per cell; the
            // normal's scale does not matter).
            let grad = |p: IVec3| {
                Vec3::new(
                    at(p + IVec3::X) - at(p - IVec3::X),
                    at(p + IVec3::Y) - at(p - IVec3::Y),
                    at(p + IVec3::Z) - at(p - IVec3::Z),
                )
            };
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
                        let g0 = base + o;
                        for (pi, poly) in table[mask].iter().enumerate() {
                            let mut keys = [0u64; 13];
                            let mut centre = Vec3::ZERO;
                            let mut centre_n = Vec3::ZERO;
                            for (slot, &e) in poly.edges.iter().enumerate() {
                                let (c, axis) = cube_edges[e as usize];
                                let (va, vb) = (cv[c], cv[c | (1 << axis)]);
                                let s = ((iso - va) / (vb - va)).clamp(1e-4, 1.0 - 1e-4);
                                let g = g0 + corner(c);
                                let k = edge_key(g, axis);
                                let mut p = g.as_vec3();
                                p[axis] += s;
                                keys[slot] = k;
                                centre += p;
                                // Outward normal: −∇φ, interpolated along the edge.
                                let ca = o + corner(c);
                                let cb = ca + corner(1 << axis);
                                let nrm = -(grad(ca) * (1.0 - s) + grad(cb) * s);
                                let nrm = nrm.normalize_or_zero();
                                centre_n += nrm;
                                verts.push((k, p * cell, nrm));
                            }
                            let n = poly.edges.len();
                            if poly.centre {
                                // Axis 3 and the polygon's number: a key no edge has.
                                keys[n] = edge_key(g0, 3) | ((pi as u64) << 62);
                                verts.push((
                                    keys[n],
                                    centre / n as f32 * cell,
                                    centre_n.normalize_or_zero(),
                                ));
                            }
                            for t in poly.triangles() {
                                tris.push(t.map(|i| keys[i]));
                            }
                        }
                    }
                }
            }
            (tris, verts)
        })
        .collect();
    let mut verts: Vec<(u64, Vec3, Vec3)> =
        Vec::with_capacity(parts.iter().map(|p| p.1.len()).sum());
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
    // Gradient normals; where the field is flat (a zero difference), the
    // area-weighted normal of the vertex's triangles instead.
    let mut normals: Vec<Vec3> = verts.iter().map(|v| v.2).collect();
    if normals.contains(&Vec3::ZERO) {
        let fallback = vertex_normals(&vertices, &triangles);
        for (n, f) in normals.iter_mut().zip(fallback) {
            if *n == Vec3::ZERO {
                *n = f;
            }
        }
    }
    Mesh {
        vertices,
        normals,
        triangles,
    }
}

/// Removes the connected pieces of `mesh` that enclose less than
/// `min_volume` (m³, by absolute signed volume): specks and sub-particle
/// bubbles where the kernel sum dips just across the iso level around a
/// grid vertex (at sharp edges and corners of the particle set). Keeps the
/// order of what remains; normals are kept as they were.
pub fn drop_small_pieces(mesh: Mesh, min_volume: f64) -> Mesh {
    if mesh.triangles.is_empty() || min_volume <= 0.0 {
        return mesh;
    }
    let n = mesh.vertices.len();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    fn find(p: &mut [u32], mut i: u32) -> u32 {
        while p[i as usize] != i {
            p[i as usize] = p[p[i as usize] as usize];
            i = p[i as usize];
        }
        i
    }
    for t in &mesh.triangles {
        let a = find(&mut parent, t[0]);
        for &v in &t[1..] {
            let b = find(&mut parent, v);
            if a != b {
                parent[b as usize] = a;
            }
        }
    }
    let roots: Vec<u32> = (0..n as u32).map(|v| find(&mut parent, v)).collect();
    // Signed volume per piece, about the piece's first vertex (for precision).
    let mut vol = vec![0.0f64; n];
    for t in &mesh.triangles {
        let r = roots[t[0] as usize] as usize;
        let o = mesh.vertices[r].as_dvec3();
        let [a, b, c] = t.map(|i| mesh.vertices[i as usize].as_dvec3() - o);
        vol[r] += a.dot(b.cross(c)) / 6.0;
    }
    let keep = |v: u32| vol[roots[v as usize] as usize].abs() >= min_volume;
    if (0..n as u32).all(keep) {
        return mesh;
    }
    let mut remap = vec![u32::MAX; n];
    let mut out = Mesh::default();
    for v in 0..n as u32 {
        if keep(v) {
            remap[v as usize] = out.vertices.len() as u32;
            out.vertices.push(mesh.vertices[v as usize]);
            if let Some(&nrm) = mesh.normals.get(v as usize) {
                out.normals.push(nrm);
            }
        }
    }
    out.triangles = mesh
        .triangles
        .iter()
        .filter(|t| keep(t[0]))
        .map(|t| t.map(|i| remap[i as usize]))
        .collect();
    out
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
            let polys = &case_table()[mask];
            assert!(!polys.is_empty(), "case {mask} has no polygons");
            let mut area = Vec3::ZERO;
            for poly in polys {
                let mut pts: Vec<Vec3> = poly.edges.iter().map(|&k| mid(k)).collect();
                pts.push(pts.iter().sum::<Vec3>() / pts.len() as f32);
                for [a, b, c] in poly.triangles() {
                    area += (pts[b] - pts[a]).cross(pts[c] - pts[a]);
                }
            }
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
