//! The density field on a sparse, narrow-band grid.
//!
//! Grid vertices sit at `cell · (i, j, k)` (anchored at the world origin, so
//! the grid does not shift with the particles' bounding box). Vertices are
//! grouped in blocks of 8³. A block exists only where some kernel's support
//! (plus one cell) reaches it; of those, only *band* blocks, reached by a
//! kernel of a particle near the surface, have their field evaluated. The
//! others lie where every nearby particle has a full neighbourhood: the field
//! there is the interior value and is not computed. So the cost follows the
//! surface, not the volume or the bounding box.
//!
//! Why that is safe: moving from a point covered by interior kernels to an
//! uncovered one, the last kernel crossed must belong to a near-surface
//! particle (an interior particle's full neighbourhood of radius r > h
//! reaches past its own support), so any block where the field changes
//! from inside to outside is a band block.

use glam::{IVec3, Vec3};
use rayon::prelude::*;

use super::anisotropy::Kernel;
use super::neighbors::CellMap;

/// Vertices per block edge.
pub const BLOCK: i32 = 8;
/// Vertices per block.
pub const BLOCK_VERTS: usize = (BLOCK * BLOCK * BLOCK) as usize;
const KEY_OFFSET: i64 = 1 << 20;

/// What is known about a block's field.
#[derive(Clone, Debug, PartialEq)]
pub enum BlockField {
    /// Evaluated at every vertex (x fastest, then y, z).
    Band(Vec<f32>),
    /// Deep inside the fluid: the interior value everywhere.
    Interior,
}

/// A sparse field: blocks sorted by key (z, y, x).
pub struct DensityGrid {
    /// Cell edge, m.
    pub cell: f32,
    /// Value of interior blocks (above any iso level used).
    pub interior_value: f32,
    /// Block coordinates, sorted.
    pub keys: Vec<IVec3>,
    /// Field of each block in `keys`.
    pub fields: Vec<BlockField>,
    index: CellMap<u32>,
}

fn pack(b: IVec3) -> u64 {
    (((b.z as i64 + KEY_OFFSET) as u64) << 42)
        | (((b.y as i64 + KEY_OFFSET) as u64) << 21)
        | ((b.x as i64 + KEY_OFFSET) as u64)
}

fn unpack(k: u64) -> IVec3 {
    let m = (1u64 << 21) - 1;
    IVec3::new(
        ((k & m) as i64 - KEY_OFFSET) as i32,
        (((k >> 21) & m) as i64 - KEY_OFFSET) as i32,
        ((k >> 42) as i64 - KEY_OFFSET) as i32,
    )
}

/// Range of vertex indices (inclusive) covered by a kernel's box, padded by `pad` cells.
fn vertex_range(k: &Kernel, inv_cell: f32, pad: i32) -> (IVec3, IVec3) {
    let lo = ((k.center - k.half_extent) * inv_cell).ceil().as_ivec3() - IVec3::splat(pad);
    let hi = ((k.center + k.half_extent) * inv_cell).floor().as_ivec3() + IVec3::splat(pad);
    (lo, hi)
}

impl DensityGrid {
    /// Evaluates the field of `kernels` on the band blocks of a grid of cell `cell`.
    /// Fails when the particles span more than the grid's index range.
    pub fn build(kernels: &[Kernel], cell: f32, interior_value: f32) -> Result<Self, String> {
        let inv_cell = 1.0 / cell;
        let limit = (KEY_OFFSET - 4) as f32 * BLOCK as f32 * cell;
        if let Some(k) = kernels
            .iter()
            .find(|k| k.center.abs().max_element() + k.half_extent.max_element() >= limit)
        {
            return Err(format!(
                "a particle at {} lies beyond the surface grid's reach ({limit} m from the origin at this cell size)",
                k.center
            ));
        }
        // (block, kernel) pairs for every block a kernel's padded support touches.
        let mut pairs: Vec<(u64, u32)> = kernels
            .par_iter()
            .enumerate()
            .flat_map_iter(|(i, k)| {
                let (lo, hi) = vertex_range(k, inv_cell, 1);
                let (blo, bhi) = (
                    lo.div_euclid(IVec3::splat(BLOCK)),
                    hi.div_euclid(IVec3::splat(BLOCK)),
                );
                let mut out = Vec::with_capacity(8);
                for z in blo.z..=bhi.z {
                    for y in blo.y..=bhi.y {
                        for x in blo.x..=bhi.x {
                            out.push((pack(IVec3::new(x, y, z)), i as u32));
                        }
                    }
                }
                out
            })
            .collect();
        pairs.par_sort_unstable();
        // Group by block.
        let mut groups: Vec<(u64, usize, usize)> = Vec::new();
        let mut start = 0;
        for i in 1..=pairs.len() {
            if i == pairs.len() || pairs[i].0 != pairs[start].0 {
                groups.push((pairs[start].0, start, i));
                start = i;
            }
        }
        let fields: Vec<BlockField> = groups
            .par_iter()
            .map(|&(key, a, b)| {
                let members = &pairs[a..b];
                if !members
                    .iter()
                    .any(|&(_, k)| kernels[k as usize].near_surface)
                {
                    return BlockField::Interior;
                }
                let base = unpack(key) * BLOCK;
                let mut values = vec![0.0f32; BLOCK_VERTS];
                for &(_, k) in members {
                    splat(&kernels[k as usize], base, cell, inv_cell, &mut values);
                }
                BlockField::Band(values)
            })
            .collect();
        let keys: Vec<IVec3> = groups.iter().map(|g| unpack(g.0)).collect();
        let index = keys
            .iter()
            .enumerate()
            .map(|(i, &k)| (k, i as u32))
            .collect();
        Ok(DensityGrid {
            cell,
            interior_value,
            keys,
            fields,
            index,
        })
    }

    /// Number of blocks whose field was evaluated.
    pub fn band_blocks(&self) -> usize {
        self.fields
            .iter()
            .filter(|f| matches!(f, BlockField::Band(_)))
            .count()
    }

    /// The field of block `key`, if it exists.
    pub fn block(&self, key: IVec3) -> Option<&BlockField> {
        self.index.get(&key).map(|&i| &self.fields[i as usize])
    }

    /// The blocks whose cells may hold the surface: every existing block and
    /// the missing blocks just below one (their top cells touch it). Sorted.
    pub fn blocks_to_mesh(&self) -> Vec<IVec3> {
        let mut out: Vec<IVec3> = Vec::with_capacity(self.keys.len() * 2);
        for &k in &self.keys {
            for dz in 0..2 {
                for dy in 0..2 {
                    for dx in 0..2 {
                        out.push(k - IVec3::new(dx, dy, dz));
                    }
                }
            }
        }
        out.sort_unstable_by_key(|k| (k.z, k.y, k.x));
        out.dedup();
        out
    }

    /// Edge of the cube [`cell_values`](Self::cell_values) returns.
    pub const HALO_CUBE: usize = BLOCK as usize + 3;

    /// The values at the vertices of block `key`'s cells and one layer more
    /// on every side (for central differences): local vertex offsets −1..=9,
    /// stored at index offset + 1, x fastest. `None` when the cells' own
    /// vertices (offsets 0..=8) are all one constant: no surface crosses there.
    pub fn cell_values(&self, key: IVec3) -> Option<Vec<f32>> {
        let mut kinds = [0u8; 8]; // 0 missing, 1 interior, 2 band
        for (n, k) in kinds.iter_mut().enumerate() {
            let off = IVec3::new((n & 1) as i32, ((n >> 1) & 1) as i32, ((n >> 2) & 1) as i32);
            *k = match self.block(key + off) {
                None => 0,
                Some(BlockField::Interior) => 1,
                Some(BlockField::Band(_)) => 2,
            };
        }
        if kinds.iter().all(|&k| k == kinds[0] && k != 2) {
            return None;
        }
        const N: usize = DensityGrid::HALO_CUBE;
        let mut fields: [Option<&BlockField>; 27] = [None; 27];
        for (n, f) in fields.iter_mut().enumerate() {
            let off = IVec3::new(
                (n % 3) as i32 - 1,
                ((n / 3) % 3) as i32 - 1,
                (n / 9) as i32 - 1,
            );
            *f = self.block(key + off);
        }
        let b = BLOCK;
        let mut out = vec![0.0f32; N * N * N];
        for z in 0..N as i32 {
            for y in 0..N as i32 {
                for x in 0..N as i32 {
                    let u = IVec3::new(x, y, z) - IVec3::ONE;
                    let blk = u.div_euclid(IVec3::splat(b));
                    let inner = u.rem_euclid(IVec3::splat(b));
                    let n = (blk.x + 1) + 3 * (blk.y + 1) + 9 * (blk.z + 1);
                    let v = match fields[n as usize] {
                        None => 0.0,
                        Some(BlockField::Interior) => self.interior_value,
                        Some(BlockField::Band(vals)) => {
                            vals[(inner.x + b * (inner.y + b * inner.z)) as usize]
                        }
                    };
                    out[x as usize + N * (y as usize + N * z as usize)] = v;
                }
            }
        }
        Some(out)
    }
}

/// Adds kernel `k` to the vertices of the block whose first vertex is `base`.
fn splat(k: &Kernel, base: IVec3, cell: f32, inv_cell: f32, values: &mut [f32]) {
    let (lo, hi) = vertex_range(k, inv_cell, 0);
    let lo = lo.max(base);
    let hi = hi.min(base + IVec3::splat(BLOCK - 1));
    if lo.cmpgt(hi).any() {
        return;
    }
    let m = &k.m;
    let b = BLOCK as usize;
    for z in lo.z..=hi.z {
        let dz = z as f32 * cell - k.center.z;
        for y in lo.y..=hi.y {
            let dy = y as f32 * cell - k.center.y;
            // q² = m_xx dx² + 2 dx (m_xy dy + m_xz dz) + (m_yy dy² + 2 m_yz dy dz + m_zz dz²)
            let c0 = m[3] * dy * dy + 2.0 * m[4] * dy * dz + m[5] * dz * dz;
            let c1 = 2.0 * (m[1] * dy + m[2] * dz);
            let row = ((y - base.y) as usize + b * (z - base.z) as usize) * b;
            for x in lo.x..=hi.x {
                let dx = x as f32 * cell - k.center.x;
                let t = (1.0 - (m[0] * dx * dx + c1 * dx + c0)).max(0.0);
                values[row + (x - base.x) as usize] += k.amp * t * t * t;
            }
        }
    }
}

/// World position of grid vertex `v`.
pub fn vertex_position(v: IVec3, cell: f32) -> Vec3 {
    v.as_vec3() * cell
}
