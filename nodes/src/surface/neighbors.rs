//! Fixed-radius neighbourhoods of every particle, cell by cell: particles are
//! bucketed into cells of half the radius; for each cell the particles
//! of the cells that can hold a point within the radius of it (the 5³
//! around it) are gathered once into flat arrays, and every particle
//! of the cell runs over those arrays (a tight loop the compiler vectorizes,
//! instead of a hash lookup per particle and cell).

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

use glam::{IVec3, Vec3};
use rayon::prelude::*;

/// A small multiplicative hasher for integer cell keys (std's SipHash is
/// built for untrusted keys and costs several times more here).
#[derive(Default)]
pub struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_i32(&mut self, i: i32) {
        self.write_u64(i as u32 as u64);
    }
    fn write_u64(&mut self, i: u64) {
        self.0 = (self.0.rotate_left(5) ^ i).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
}

/// Hash map keyed by cell or block coordinates.
pub type CellMap<V> = HashMap<IVec3, V, BuildHasherDefault<CellHasher>>;

/// Candidate arrays have a multiple of this many entries.
pub const PAD_TO: usize = 8;
/// Coordinate of padding candidates, m: far enough to weigh nothing, small
/// enough that its square stays finite in f32 (so 0 × it is 0, not NaN).
pub const FAR: f32 = 1e15;

/// Candidate neighbours of one cell's particles, as flat coordinate arrays
/// padded with far points to a multiple of [`PAD_TO`].
pub struct Candidates {
    /// x coordinates, m.
    pub x: Vec<f32>,
    /// y coordinates, m.
    pub y: Vec<f32>,
    /// z coordinates, m.
    pub z: Vec<f32>,
}

/// Cells per radius.
const SPLIT: i32 = 2;

/// Particles bucketed into cubic cells of edge `radius / SPLIT`.
pub struct CellList {
    inv_cell: f32,
    /// Particle indices ordered by cell.
    order: Vec<u32>,
    /// Non-empty cells in order, with their range in `order`.
    cells: Vec<(IVec3, u32, u32)>,
    index: CellMap<u32>,
    /// Offsets of the cells that can hold a point within the radius of some
    /// point of the centre cell, in a fixed order.
    offsets: Vec<IVec3>,
}

impl CellList {
    /// Buckets `positions` for queries of radius `radius`.
    pub fn new(positions: &[Vec3], radius: f32) -> Self {
        let inv_cell = SPLIT as f32 / radius;
        let mut keyed: Vec<(IVec3, u32)> = positions
            .iter()
            .enumerate()
            .map(|(i, &p)| ((p * inv_cell).floor().as_ivec3(), i as u32))
            .collect();
        keyed.par_sort_unstable_by_key(|&(k, i)| (k.z, k.y, k.x, i));
        let mut cells = Vec::new();
        let mut start = 0usize;
        for i in 1..=keyed.len() {
            if i == keyed.len() || keyed[i].0 != keyed[start].0 {
                cells.push((keyed[start].0, start as u32, i as u32));
                start = i;
            }
        }
        let index = cells
            .iter()
            .enumerate()
            .map(|(n, c)| (c.0, n as u32))
            .collect();
        // Closest points of the centre cell and a cell at offset o are
        // max(|o| − 1, 0) cells apart per axis.
        let mut offsets = Vec::new();
        for dz in -SPLIT..=SPLIT {
            for dy in -SPLIT..=SPLIT {
                for dx in -SPLIT..=SPLIT {
                    let o = IVec3::new(dx, dy, dz);
                    let gap = (o.abs() - IVec3::ONE).max(IVec3::ZERO);
                    if gap.length_squared() < SPLIT * SPLIT {
                        offsets.push(o);
                    }
                }
            }
        }
        CellList {
            offsets,
            inv_cell,
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            cells,
            index,
        }
    }

    /// `f(x_i, candidates)` for every particle `i`, returned in particle
    /// order. The candidates hold every particle within the radius of `x_i`
    /// (and some farther), in a fixed order, so results are deterministic.
    pub fn map<T: Send>(
        &self,
        positions: &[Vec3],
        f: impl Fn(Vec3, &Candidates) -> T + Sync,
    ) -> Vec<T> {
        let per_cell: Vec<Vec<(u32, T)>> = self
            .cells
            .par_iter()
            .map(|&(key, a, b)| {
                let mut cand = Candidates {
                    x: Vec::new(),
                    y: Vec::new(),
                    z: Vec::new(),
                };
                for &o in &self.offsets {
                    if let Some(&n) = self.index.get(&(key + o)) {
                        let (_, s, e) = self.cells[n as usize];
                        for &j in &self.order[s as usize..e as usize] {
                            let p = positions[j as usize];
                            cand.x.push(p.x);
                            cand.y.push(p.y);
                            cand.z.push(p.z);
                        }
                    }
                }
                // Pad to whole chunks of PAD_TO with far points (weight 0).
                while !cand.x.len().is_multiple_of(PAD_TO) {
                    cand.x.push(FAR);
                    cand.y.push(FAR);
                    cand.z.push(FAR);
                }
                self.order[a as usize..b as usize]
                    .iter()
                    .map(|&i| (i, f(positions[i as usize], &cand)))
                    .collect()
            })
            .collect();
        let mut out: Vec<Option<T>> = (0..positions.len()).map(|_| None).collect();
        for cell in per_cell {
            for (i, v) in cell {
                out[i as usize] = Some(v);
            }
        }
        out.into_iter()
            .map(|v| v.expect("every particle is in a cell"))
            .collect()
    }

    /// Cell edge used for bucketing, m.
    pub fn cell(&self) -> f32 {
        1.0 / self.inv_cell
    }
}
