//! A uniform cell list for fixed-radius neighbour queries: particles sorted
//! by cell, cells found through a hash map. Built once per reconstruction.

use std::collections::HashMap;

use glam::{IVec3, Vec3};

/// Particles bucketed into cubic cells of edge `cell` (≥ the query radius).
pub struct CellList {
    inv_cell: f32,
    /// Particle indices ordered by cell.
    order: Vec<u32>,
    /// Cell -> range in `order`.
    ranges: HashMap<IVec3, (u32, u32)>,
}

impl CellList {
    /// Buckets `positions` into cells of edge `cell`.
    pub fn new(positions: &[Vec3], cell: f32) -> Self {
        let inv_cell = 1.0 / cell;
        let key = |p: Vec3| (p * inv_cell).floor().as_ivec3();
        let mut keyed: Vec<(IVec3, u32)> = positions
            .iter()
            .enumerate()
            .map(|(i, &p)| (key(p), i as u32))
            .collect();
        keyed.sort_unstable_by_key(|&(k, i)| (k.z, k.y, k.x, i));
        let mut ranges = HashMap::with_capacity(keyed.len() / 4 + 1);
        let mut start = 0usize;
        for i in 1..=keyed.len() {
            if i == keyed.len() || keyed[i].0 != keyed[start].0 {
                ranges.insert(keyed[start].0, (start as u32, i as u32));
                start = i;
            }
        }
        CellList {
            inv_cell,
            order: keyed.into_iter().map(|(_, i)| i).collect(),
            ranges,
        }
    }

    /// Calls `f(j, x_j)` for every particle in the 27 cells around `x`, in a
    /// fixed order (so sums over neighbours are deterministic).
    pub fn for_each_near(&self, positions: &[Vec3], x: Vec3, mut f: impl FnMut(usize, Vec3)) {
        let c = (x * self.inv_cell).floor().as_ivec3();
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    if let Some(&(a, b)) = self.ranges.get(&(c + IVec3::new(dx, dy, dz))) {
                        for &j in &self.order[a as usize..b as usize] {
                            f(j as usize, positions[j as usize]);
                        }
                    }
                }
            }
        }
    }
}
