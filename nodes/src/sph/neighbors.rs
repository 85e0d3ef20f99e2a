//! Neighbour search: a dense cell grid (cell size = support radius) whose
//! cells are numbered along a z-order (Morton) curve, a counting sort of the
//! particles by that number each step (so particles close in space are close
//! in memory, Ihmsen et al. 2011), and per-chunk neighbour lists holding the
//! kernel gradient of each pair.
//!
//! Work is split into chunks of whole cells (contiguous particle ranges)
//! chosen from the data alone, so every sum is taken in the same order
//! whatever the number of threads: results are deterministic.

use glam::{DVec3, Vec3};
use half::f16;
use rayon::prelude::*;

/// Index ranges (rank runs or wall ranges) of a cell's neighbourhood.
type Ranges<'a> = &'a [(u32, u32)];

use super::forces::VISCOSITY_EPS;
use super::kernel::CubicSpline;
use super::simd::{self, Lanes};

/// Target number of particles per work chunk.
const CHUNK: usize = 512;

/// Spreads the low 21 bits of `v` to every third bit.
fn spread3(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | x << 32) & 0x1f00000000ffff;
    x = (x | x << 16) & 0x1f0000ff0000ff;
    x = (x | x << 8) & 0x100f00f00f00f00f;
    x = (x | x << 4) & 0x10c30c30c30c30c3;
    x = (x | x << 2) & 0x1249249249249249;
    x
}

/// Morton code of cell coordinates.
pub fn morton(x: u32, y: u32, z: u32) -> u64 {
    spread3(x as u64) | spread3(y as u64) << 1 | spread3(z as u64) << 2
}

/// A dense grid over a fixed region, cells ranked along the z-order curve.
pub struct Grid {
    lo: Vec3,
    inv_cell: f32,
    dims: [u32; 3],
    /// Linear cell index (x fastest) → z-order rank.
    rank_of: Vec<u32>,
    /// Rank → cell coordinates.
    coords: Vec<[u32; 3]>,
}

impl Grid {
    /// Cells of size `cell` covering `lo..hi`. Positions outside are
    /// clamped into the border cells, which keeps the search exact.
    pub fn new(lo: DVec3, hi: DVec3, cell: f64) -> Grid {
        let n = ((hi - lo) / cell).ceil().max(DVec3::ONE);
        let dims = [n.x as u32, n.y as u32, n.z as u32];
        let count = dims.iter().map(|&d| d as usize).product::<usize>();
        let mut cells: Vec<(u64, u32)> = Vec::with_capacity(count);
        for z in 0..dims[2] {
            for y in 0..dims[1] {
                for x in 0..dims[0] {
                    let lin = x + dims[0] * (y + dims[1] * z);
                    cells.push((morton(x, y, z), lin));
                }
            }
        }
        cells.sort_unstable();
        let mut rank_of = vec![0; count];
        let mut coords = vec![[0; 3]; count];
        for (r, &(_, lin)) in cells.iter().enumerate() {
            rank_of[lin as usize] = r as u32;
            let x = lin % dims[0];
            let y = (lin / dims[0]) % dims[1];
            let z = lin / (dims[0] * dims[1]);
            coords[r] = [x, y, z];
        }
        Grid {
            lo: lo.as_vec3(),
            inv_cell: (1.0 / cell) as f32,
            dims,
            rank_of,
            coords,
        }
    }

    /// Number of cells.
    pub fn cells(&self) -> usize {
        self.rank_of.len()
    }

    fn coord(&self, x: Vec3) -> [u32; 3] {
        let c = (x - self.lo) * self.inv_cell;
        let f = |v: f32, d: u32| (v.max(0.0) as u32).min(d - 1);
        [
            f(c.x, self.dims[0]),
            f(c.y, self.dims[1]),
            f(c.z, self.dims[2]),
        ]
    }

    /// The z-order rank of the cell holding `x`.
    pub fn rank(&self, x: Vec3) -> u32 {
        let [a, b, c] = self.coord(x);
        self.rank_of[(a + self.dims[0] * (b + self.dims[1] * c)) as usize]
    }

    /// Ranks of the (up to 27) cells around the cell of rank `r`, in a fixed order.
    pub fn around(&self, r: u32, out: &mut Vec<u32>) {
        out.clear();
        let [x, y, z] = self.coords[r as usize];
        for dz in -1i64..=1 {
            let zz = z as i64 + dz;
            if zz < 0 || zz >= self.dims[2] as i64 {
                continue;
            }
            for dy in -1i64..=1 {
                let yy = y as i64 + dy;
                if yy < 0 || yy >= self.dims[1] as i64 {
                    continue;
                }
                for dx in -1i64..=1 {
                    let xx = x as i64 + dx;
                    if xx < 0 || xx >= self.dims[0] as i64 {
                        continue;
                    }
                    let lin = xx as usize
                        + self.dims[0] as usize
                            * (yy as usize + self.dims[1] as usize * zz as usize);
                    out.push(self.rank_of[lin]);
                }
            }
        }
    }
}

/// Particles counted into cells: `start[r]..start[r + 1]` are the sorted
/// indices of the particles in the cell of rank `r`.
#[derive(Default)]
pub struct CellIndex {
    /// Per-cell start offsets (length cells + 1).
    pub start: Vec<u32>,
}

/// Sorts positions into cell order: fills `keys` (see [`cell_keys`]) and
/// `cells`, and returns in `perm` the old index of each new slot.
pub fn sort_by_cell(
    grid: &Grid,
    x: &[Vec3],
    keys: &mut Vec<u32>,
    cells: &mut CellIndex,
    perm: &mut Vec<u32>,
) {
    cell_keys(grid, x, keys);
    sort_keys(grid, keys, cells, perm);
}

/// The z-order rank of the cell of each position, into `keys`.
pub fn cell_keys(grid: &Grid, x: &[Vec3], keys: &mut Vec<u32>) {
    keys.resize(x.len(), 0);
    keys.par_chunks_mut(4096)
        .zip(x.par_chunks(4096))
        .for_each(|(k, x)| {
            for (k, p) in k.iter_mut().zip(x) {
                *k = grid.rank(*p);
            }
        });
}

/// Sorts by the cell ranks `keys` (of `grid`): fills `cells`, and returns
/// in `perm` the old index of each new slot (a stable counting sort, O(n)).
pub fn sort_keys(grid: &Grid, keys: &[u32], cells: &mut CellIndex, perm: &mut Vec<u32>) {
    let nc = grid.cells();
    cells.start.clear();
    cells.start.resize(nc + 1, 0);
    for &k in keys.iter() {
        cells.start[k as usize + 1] += 1;
    }
    for c in 0..nc {
        cells.start[c + 1] += cells.start[c];
    }
    let mut cursor: Vec<u32> = cells.start[..nc].to_vec();
    perm.clear();
    perm.resize(keys.len(), 0);
    for (i, &k) in keys.iter().enumerate() {
        let c = &mut cursor[k as usize];
        perm[*c as usize] = i as u32;
        *c += 1;
    }
}

/// One chunk of the neighbour lists: the particles `begin..end` (sorted
/// order), all in cells `cell_begin..cell_end`.
#[derive(Default)]
pub struct Chunk {
    pub begin: usize,
    pub end: usize,
    cell_begin: u32,
    cell_end: u32,
    /// `offsets[i - begin]..offsets[i - begin + 1]` index the neighbours and
    /// `g*` of particle i.
    pub offsets: Vec<u32>,
    /// Fluid neighbour indices (sorted order), self excluded, as 16-bit
    /// offsets from `base` (`narrow`, ending in [`Chunk::PAD`] zeros) or
    /// whole in `nbr` (a chunk whose candidates span more than
    /// [`Chunk::NARROW_SPAN`] indices). The lists are streamed seven times a
    /// substep: 10–12 B per pair instead of 12–14 B.
    pub nbr16: Vec<u16>,
    pub nbr: Vec<u32>,
    pub base: u32,
    pub narrow: bool,
    /// Every neighbour index of the chunk lies below this (the end of its
    /// candidates' index range; see [`Pairs::hi`]).
    pub hi: u32,
    /// The pair's kernel gradient V_j ∇W_ij = V_j (x_i − x_j) (dW/dr)/r, 1/m,
    /// by component (struct of arrays). Stored whole, not as the scalar
    /// (dW/dr)/r, so the pressure passes stream it instead of gathering
    /// x_j for every pair (gathers are what those passes wait on).
    ///
    /// As IEEE half precision (relative rounding ≤ 2⁻¹¹ ≈ 4.9e-4; round to
    /// nearest is odd in the sign, so g_ji = −g_ij still holds exactly and
    /// the pair forces stay antisymmetric): the lists are read six times a
    /// substep and written once, ~20 B per pair as f32 against 12 B now,
    /// ~28 MB at the dam break, more than the caches hold. Each array ends
    /// with [`Chunk::PAD`] zeros, so a block of 16 loads whole from any
    /// particle's list (see [`Pairs`]).
    pub gx: Vec<f16>,
    pub gy: Vec<f16>,
    pub gz: Vec<f16>,
    /// The pair's viscosity factor c_ij = 1/(s_ij (|x_ij|² + ε h²)), m, with
    /// s_ij the scalar of V_j ∇W_ij = s_ij x_ij (1/m²) and ε =
    /// `forces::VISCOSITY_EPS` (0 where s_ij = 0): (v_ij·x_ij)/(|x_ij|² + εh²)
    /// = (v_ij·V_j ∇W_ij) c_ij, so the viscosity pass gathers no x_j and
    /// divides nothing (it was 16 % of a dam-break step, now 12 %).
    /// Half precision like `g*`, clamped to ±[`CV_MAX`]: c_ij grows without
    /// bound as s_ij → 0 at the support's edge, where its term
    /// (v_ij·g_ij) c_ij g_ij ∝ s_ij vanishes (the clamp acts above
    /// r = 0.997 h and changes only such vanishing terms).
    pub cv: Vec<f16>,
    /// Σ max(ρ_i/ρ0 − 1, 0) over the chunk's particles, in particle order
    /// (the density error's share of the chunk, found with the densities).
    pub compression: f64,
    /// The largest ρ_i/ρ0 − 1 in the chunk.
    pub compression_max: f64,
}

/// The largest |c_ij| kept (see [`Chunk::cv`]): the largest finite f16.
pub const CV_MAX: f32 = 65504.0;

/// Neighbour indices of one particle (see [`Chunk::nbr16`]).
#[derive(Clone, Copy)]
pub enum Index<'a> {
    /// `len` offsets from `base`; `rel` runs at least [`Chunk::PAD`]
    /// entries past them.
    Narrow {
        rel: &'a [u16],
        len: usize,
        base: u32,
    },
    Wide(&'a [u32]),
}

/// One particle's neighbours and pair gradients (see [`Chunk`]): `idx` is
/// the list; `gx`, `gy`, `gz` and `cv` start at the same pair and run at
/// least [`Chunk::PAD`] entries past its end (the next particles' pairs or
/// the chunk's zero padding), so blocks of 16 load without masks.
#[derive(Clone, Copy)]
pub struct Pairs<'a> {
    pub idx: Index<'a>,
    /// Every index of the list lies below this: where it is below the
    /// length of an array of `Vec3`, a 16-byte read at any neighbour's
    /// element stays inside the array (the AVX2 passes read rows so).
    pub hi: u32,
    pub gx: &'a [f16],
    pub gy: &'a [f16],
    pub gz: &'a [f16],
    pub cv: &'a [f16],
}

impl Pairs<'_> {
    /// Number of neighbours.
    #[inline(always)]
    pub fn len(&self) -> usize {
        match self.idx {
            Index::Narrow { len, .. } => len,
            Index::Wide(w) => w.len(),
        }
    }

    /// The index of neighbour `k` (< `len()`).
    #[inline(always)]
    pub fn index(&self, k: usize) -> usize {
        match self.idx {
            Index::Narrow { rel, len, base } => {
                assert!(k < len);
                base as usize + rel[k] as usize
            }
            Index::Wide(w) => w[k] as usize,
        }
    }

    /// Whether there are none.
    #[inline(always)]
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Neighbour `k`: its index and V_j ∇W_ij.
    #[inline(always)]
    pub fn get(&self, k: usize) -> (usize, Vec3) {
        (
            self.index(k),
            Vec3::new(
                self.gx[k].to_f32(),
                self.gy[k].to_f32(),
                self.gz[k].to_f32(),
            ),
        )
    }

    /// Whether the pair arrays run [`Chunk::PAD`] entries past the list.
    #[inline(always)]
    pub fn padded(&self) -> bool {
        let m = self.len() + Chunk::PAD;
        let idx = match self.idx {
            Index::Narrow { rel, .. } => rel.len() >= m,
            Index::Wide(_) => true,
        };
        idx && self.gx.len() >= m && self.gy.len() >= m && self.gz.len() >= m && self.cv.len() >= m
    }
}

impl Chunk {
    /// Zeros at the end of each `g*` and `cv` array: a 16-wide block that
    /// starts inside a list stays inside the array.
    pub const PAD: usize = 15;

    /// The most indices a chunk's 16-bit offsets cover.
    pub const NARROW_SPAN: u32 = 1 << 16;

    /// Neighbours and pair gradients of particle `i` (which must be in this
    /// chunk and have its list built).
    #[inline(always)]
    pub fn of(&self, i: usize) -> Pairs<'_> {
        let a = self.offsets[i - self.begin] as usize;
        let b = self.offsets[i - self.begin + 1] as usize;
        let e = self.gx.len();
        debug_assert!(e >= b + Self::PAD);
        Pairs {
            hi: self.hi,
            idx: if self.narrow {
                Index::Narrow {
                    rel: &self.nbr16[a..self.nbr16.len()],
                    len: b - a,
                    base: self.base,
                }
            } else {
                Index::Wide(&self.nbr[a..b])
            },
            gx: &self.gx[a..e],
            gy: &self.gy[a..e],
            gz: &self.gz[a..e],
            cv: &self.cv[a..e],
        }
    }

    /// Empties the lists, leaving the padding; the neighbours will be
    /// indices in `lo..hi`, stored narrow if they can be.
    fn clear(&mut self, lo: u32, hi: u32) {
        self.compression = 0.0;
        self.compression_max = f64::NEG_INFINITY;
        self.offsets.clear();
        self.nbr.clear();
        self.nbr16.clear();
        self.nbr16.resize(Self::PAD, 0);
        self.base = lo;
        self.hi = hi;
        self.narrow = hi.saturating_sub(lo) <= Self::NARROW_SPAN;
        for g in self.g_mut() {
            g.clear();
            g.resize(Self::PAD, f16::ZERO);
        }
    }

    /// The half-precision arrays, in the order `simd::kernel_sums` writes them.
    fn g_mut(&mut self) -> [&mut Vec<f16>; 4] {
        [&mut self.gx, &mut self.gy, &mut self.gz, &mut self.cv]
    }

    /// Appends one pair: neighbour j, V_j ∇W_ij and c_ij (scalar path),
    /// keeping the padding.
    fn push_pair(&mut self, j: u32, g: Vec3, cv: f32) {
        if self.narrow {
            let n = self.nbr16.len() - Self::PAD;
            self.nbr16[n] = (j - self.base) as u16;
            self.nbr16.push(0);
        } else {
            self.nbr.push(j);
        }
        let cv = cv.clamp(-CV_MAX, CV_MAX);
        for (a, v) in self.g_mut().into_iter().zip([g.x, g.y, g.z, cv]) {
            let n = a.len() - Self::PAD;
            a[n] = f16::from_f32(v);
            a.push(f16::ZERO);
        }
    }
}

/// What the neighbour pass computes for each particle besides its list.
///
/// `grad_f` and `density` lead, in this order (`repr(C)`): the surface
/// tension's vector pass reads both of a neighbour as one 16-byte row.
#[derive(Clone, Copy, Default)]
#[repr(C)]
pub struct Local {
    /// Σ_j V_j ∇W_ij over the fluid neighbours, 1/m: h times it is the
    /// surface normal of Akinci et al. 2013 (Eq. 5), found with the
    /// densities instead of in a pass of its own.
    pub grad_f: Vec3,
    /// ρ_i / ρ0 = Σ_j V_j W_ij (fluid, self included) + Σ_b ψ_b W_ib.
    pub density: f32,
    /// Σ_b ψ_b ∇W_ib (boundary part of the density gradient), 1/m.
    pub grad_b: Vec3,
    /// DFSPH factor α_i = 1 / ((g_f + 2 g_b)·(g_f + g_b) + Σ_j |V_j ∇W_ij|²), m²,
    /// with g_f = Σ_j V_j ∇W_ij and g_b = Σ_b ψ_b ∇W_ib.
    pub alpha: f32,
    /// Number of fluid neighbours.
    pub count: u32,
    /// Number of fluid neighbours plus the boundary neighbours counted in
    /// fluid particles' volumes (ψ_b / V each: 1 for walls at the fluid's
    /// spacing, 1/8 at half of it, so a full neighbourhood counts the same
    /// at any wall spacing).
    pub count_all: u32,
}

/// Positions as struct of arrays, m.
#[derive(Default)]
pub struct Soa {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
}

impl Soa {
    /// The arrays carry [`Soa::PAD`] zeros past the last point (whole-block reads).
    pub fn new(p: &[Vec3]) -> Soa {
        let pad = |mut v: Vec<f32>| {
            v.resize(p.len() + Self::PAD, 0.0);
            v
        };
        Soa {
            x: pad(p.par_iter().map(|p| p.x).collect()),
            y: pad(p.par_iter().map(|p| p.y).collect()),
            z: pad(p.par_iter().map(|p| p.z).collect()),
        }
    }

    /// Readable elements past the last point.
    pub const PAD: usize = 32;

    /// Makes room for `n` points plus the padding (contents unspecified).
    pub fn resize(&mut self, n: usize) {
        for v in [&mut self.x, &mut self.y, &mut self.z] {
            v.resize(n + Self::PAD, 0.0);
        }
    }
}

/// Static boundary particles, sorted into the same grid once.
pub struct BoundarySet {
    pub x: Vec<Vec3>,
    /// The same positions as struct of arrays (candidate gathering copies runs of them).
    pub soa: Soa,
    pub cells: CellIndex,
    /// Volume ψ_b of each boundary particle, m³.
    pub volume: f32,
}

impl BoundarySet {
    pub fn new(grid: &Grid, x: Vec<Vec3>, volume: f32) -> Self {
        let mut keys = Vec::new();
        let mut cells = CellIndex::default();
        let mut perm = Vec::new();
        sort_by_cell(grid, &x, &mut keys, &mut cells, &mut perm);
        let x: Vec<Vec3> = perm.iter().map(|&p| x[p as usize]).collect();
        let soa = Soa::new(&x);
        BoundarySet {
            x,
            soa,
            cells,
            volume,
        }
    }
}

/// `n` boundary neighbours in fluid particles, at `weight` = ψ_b / V each
/// (see `Local::count_all`).
#[inline(always)]
fn wall_count(n: usize, weight: f32) -> u32 {
    (n as f32 * weight).round() as u32
}

/// Splits cells into chunks of about `CHUNK` particles (data-determined).
pub fn make_chunks(cells: &CellIndex, chunks: &mut Vec<Chunk>) {
    let nc = cells.start.len() - 1;
    let n = cells.start[nc] as usize;
    let mut k = 0;
    let mut c = 0u32;
    while (c as usize) < nc && (cells.start[c as usize] as usize) < n {
        let begin = cells.start[c as usize] as usize;
        let mut e = c;
        while (e as usize) < nc && (cells.start[e as usize] as usize) < begin + CHUNK {
            e += 1;
        }
        if k == chunks.len() {
            chunks.push(Chunk::default());
        }
        let ch = &mut chunks[k];
        ch.begin = begin;
        ch.end = cells.start[e as usize] as usize;
        ch.cell_begin = c;
        ch.cell_end = e;
        k += 1;
        c = e;
    }
    chunks.truncate(k);
}

/// Splits `data` into the chunks' particle ranges.
pub fn split_mut<'a, T>(chunks: &[Chunk], mut data: &'a mut [T]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(chunks.len());
    let mut at = 0;
    for ch in chunks {
        let (a, b) = data.split_at_mut(ch.end - at);
        out.push(a);
        data = b;
        at = ch.end;
    }
    out
}

/// [`split_mut`] of `data` if given, else one `None` per chunk.
pub fn split_opt<'a, T>(chunks: &[Chunk], data: Option<&'a mut [T]>) -> Vec<Option<&'a mut [T]>> {
    match data {
        Some(d) => split_mut(chunks, d).into_iter().map(Some).collect(),
        None => (0..chunks.len()).map(|_| None).collect(),
    }
}

/// Candidate positions gathered from the 27 cells around one cell, as
/// struct of arrays so the distance filter runs without branches.
#[derive(Default)]
struct Candidates {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    idx: Vec<u32>,
    /// Indices (into the candidates) that passed the distance test.
    sel: Vec<u32>,
}

impl Candidates {
    fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.z.clear();
        self.idx.clear();
    }
    /// Appends the points `range` of `soa`.
    fn extend(&mut self, soa: &Soa, range: std::ops::Range<usize>) {
        self.x.extend_from_slice(&soa.x[range.clone()]);
        self.y.extend_from_slice(&soa.y[range.clone()]);
        self.z.extend_from_slice(&soa.z[range.clone()]);
        self.idx.extend(range.start as u32..range.end as u32);
    }
    /// Keeps the candidates within √h2 of the box `lo..hi` (see
    /// [`simd::Lanes::cull_to_box`]).
    ///
    /// # Safety
    /// The CPU runs `L`'s instruction set (see `simd::isa`).
    #[inline(always)]
    unsafe fn cull<L: Lanes>(&mut self, lo: Vec3, hi: Vec3, h2: f32) {
        // SAFETY: the instruction set as the caller promises; the gather
        // left 32 slots of spare capacity.
        unsafe {
            L::cull_to_box(
                &mut self.x,
                &mut self.y,
                &mut self.z,
                &mut self.idx,
                lo,
                hi,
                h2,
            )
        };
    }
    /// Replaces the candidates by the points `runs` of `soa` (see
    /// [`simd::Lanes::gather_runs`]).
    ///
    /// # Safety
    /// The CPU runs `L`'s instruction set (see `simd::isa`).
    #[inline(always)]
    unsafe fn gather<L: Lanes>(&mut self, soa: &Soa, runs: &[(u32, u32)]) {
        // SAFETY: the instruction set as the caller promises; `Soa` arrays
        // carry `Soa::PAD` elements past their points.
        unsafe {
            L::gather_runs(
                [&soa.x, &soa.y, &soa.z],
                runs,
                [&mut self.x, &mut self.y, &mut self.z],
                &mut self.idx,
            );
        }
    }
    /// Fills `sel[..returned]` with the candidates closer than √h2 to `p`,
    /// in candidate order (the scalar path; [`simd::Lanes::select`] is the
    /// vector one): a branchless compaction, since the test fails for ~85 % of the
    /// candidates, which would otherwise mispredict.
    #[inline(always)]
    fn select(&mut self, p: Vec3, h2: f32) -> usize {
        let n = self.x.len();
        self.sel.resize(n + 1, 0);
        let (xs, ys, zs) = (&self.x[..n], &self.y[..n], &self.z[..n]);
        let sel = &mut self.sel[..n + 1];
        let mut m = 0;
        for k in 0..n {
            let (dx, dy, dz) = (p.x - xs[k], p.y - ys[k], p.z - zs[k]);
            let r2 = dx * dx + dy * dy + dz * dz;
            sel[m] = k as u32;
            m += (r2 < h2) as usize;
        }
        m
    }
}

/// The vector path of one particle's sums in [`build_lists`], first stage:
/// its fluid neighbours, their indices appended to the chunk's `nbr` and
/// their offsets left in `hits`. Returns their count.
///
/// # Safety
/// The CPU runs `L`'s instruction set (see `simd::isa`); `hits` was
/// reserved for the larger of the two candidate sets.
#[inline(always)]
unsafe fn select_fluid<L: Lanes>(
    i: usize,
    xi: Vec3,
    h2: f32,
    fc: &Candidates,
    hits: &mut simd::Hits,
    ch: &mut Chunk,
) -> usize {
    // SAFETY: as the caller promises.
    unsafe {
        L::select(
            &fc.x,
            &fc.y,
            &fc.z,
            &fc.idx,
            xi,
            i as u32,
            h2,
            hits,
            if ch.narrow {
                simd::IndexOut::Narrow(&mut ch.nbr16, ch.base)
            } else {
                simd::IndexOut::Wide(&mut ch.nbr)
            },
        )
    }
}

/// What the build finds for one particle: ρ_i/ρ0, Σ_j V_j ∇W_ij,
/// Σ_j |V_j ∇W_ij|², fluid count, Σ_b ψ_b ∇W_ib, wall count, and the warm
/// start's Σ_j (k_i + k_j) V_j ∇W_ij if the sums found it.
type Sums = (f32, Vec3, f32, u32, Vec3, u32, Option<Vec3>);

/// The second stage: the kernel sums of the `m` fluid neighbours in `hits`
/// (their V_j ∇W_ij appended to the chunk's lists, and the warm start's
/// sum with `warm` = (k, k_i) where `L` fuses it), then the walls'.
///
/// # Safety
/// As [`select_fluid`]; with `warm`, the hits' indices lie inside its k.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn finish_sums<L: Lanes>(
    xi: Vec3,
    m: usize,
    h2: f32,
    bc: &Candidates,
    hits: &mut simd::Hits,
    cf: simd::SplineConsts,
    cw: simd::SplineConsts,
    ch: &mut Chunk,
    warm: Option<(&[f32], f32)>,
    wall_weight: f32,
) -> Sums {
    // SAFETY: as the caller promises.
    unsafe {
        let (rho_f, gsum, sq, pw) = L::kernel_sums::<true>(hits, m, cf, Some(ch.g_mut()), warm);
        // Walls: their sums only.
        let mb = L::select(
            &bc.x,
            &bc.y,
            &bc.z,
            &bc.idx,
            xi,
            u32::MAX,
            h2,
            hits,
            simd::IndexOut::None,
        );
        let (rho_b, gb, _, _) = if mb > 0 {
            L::kernel_sums::<false>(hits, mb, cw, None, None)
        } else {
            (0.0, Vec3::ZERO, 0.0, None)
        };
        // Self term W(0) V = kv.
        (
            cf.kv + rho_f + rho_b,
            gsum,
            sq,
            m as u32,
            gb,
            wall_count(mb, wall_weight),
            pw,
        )
    }
}

/// A pressure stiffness k (m²/s²) whose acceleration the list build applies
/// to the velocities `v` over `dt` as soon as each particle's list is known:
/// v_i −= dt (Σ_j V_j (k_i + k_j) ∇W_ij + 2 k_i Σ_b ψ_b ∇W_ib), as
/// `pressure::apply_pressure` does (the divergence solve's warm start,
/// fused here to save a pass over the lists).
pub struct WarmStart<'a> {
    pub k: &'a [f32],
    pub v: &'a mut [Vec3],
    pub dt: f32,
}

/// Builds every chunk's neighbour list and each particle's density, boundary
/// gradient and DFSPH factor (one pass over the particle pairs), and applies
/// `warm` if given. `xs` holds the positions `x` again as padded struct of
/// arrays ([`Soa::new`], [`Soa::resize`]).
#[allow(clippy::too_many_arguments)]
pub fn build_lists(
    around: &Around,
    cells: &CellIndex,
    x: &[Vec3],
    xs: &Soa,
    boundary: &BoundarySet,
    kernel: &CubicSpline,
    volume: f32,
    chunks: &mut [Chunk],
    local: &mut [Local],
    warm: Option<WarmStart<'_>>,
) {
    let h2 = kernel.h() * kernel.h();
    let parts = split_mut(chunks, local);
    let (kw, dt) = warm.as_ref().map_or((&[][..], 0.0), |w| (w.k, w.dt));
    let vparts = split_opt(
        chunks,
        warm.map(|w| {
            // Lists index particles 0..n: the gathers rely on k covering them.
            assert!(w.k.len() == x.len() && w.v.len() == x.len());
            w.v
        }),
    );
    let isa = simd::isa();
    let h = kernel.h();
    let consts = |v: f32| simd::SplineConsts {
        inv_h: 1.0 / h,
        kv: kernel.w0() * v,
        lv: 48.0 / (std::f32::consts::PI * h * h * h * h) * v,
        r_min: 1e-9 * h,
        eps: VISCOSITY_EPS * h * h,
    };
    let (cf, cw) = (consts(volume), consts(boundary.volume));
    // Candidates are gathered cell by cell as runs of `xs`.
    assert!(
        xs.x.len() >= x.len() + Soa::PAD && xs.y.len() == xs.x.len() && xs.z.len() == xs.x.len()
    );
    let cx = BuildCx {
        around,
        cells,
        x,
        xs,
        boundary,
        kernel,
        volume,
        wall_weight: boundary.volume / volume,
        h2,
        cf,
        cw,
        kw,
        dt,
    };
    chunks
        .par_iter_mut()
        .zip(parts)
        .zip(vparts)
        .for_each(|((ch, out), vout)| {
            SCRATCH.with_borrow_mut(|s| match isa {
                #[cfg(target_arch = "x86_64")]
                // SAFETY: the instruction set detected.
                simd::Isa::Avx512 => unsafe { build_chunk_avx512(&cx, ch, out, vout, s) },
                #[cfg(target_arch = "x86_64")]
                // SAFETY: the instruction set detected.
                simd::Isa::Avx2 => unsafe { build_chunk_avx2(&cx, ch, out, vout, s) },
                _ => build_chunk::<simd::Scalar>(&cx, ch, out, vout, s),
            })
        });
}

/// What [`build_chunk`] reads besides its chunk.
#[derive(Clone, Copy)]
struct BuildCx<'a> {
    around: &'a Around,
    cells: &'a CellIndex,
    x: &'a [Vec3],
    xs: &'a Soa,
    boundary: &'a BoundarySet,
    kernel: &'a CubicSpline,
    volume: f32,
    /// What a boundary neighbour counts in `Local::count_all`, ψ_b / V.
    wall_weight: f32,
    h2: f32,
    cf: simd::SplineConsts,
    cw: simd::SplineConsts,
    kw: &'a [f32],
    dt: f32,
}

/// Calls `f` with the ranges `ranges` (ascending, each starting at or after
/// the end of the one before), joining ranges that follow each other;
/// empty ranges are skipped.
#[inline(always)]
fn join_ranges(ranges: impl Iterator<Item = (u32, u32)>, mut f: impl FnMut(u32, u32)) {
    let mut run = (0, 0);
    for (a, b) in ranges {
        if a == b {
            continue;
        }
        if a == run.1 {
            run.1 = b;
        } else {
            if run.0 != run.1 {
                f(run.0, run.1);
            }
            run = (a, b);
        }
    }
    if run.0 != run.1 {
        f(run.0, run.1);
    }
}

/// The neighbourhood of each cell as the list build reads it: the runs of
/// consecutive ranks among its (up to) 27 cells, ascending (ranks that
/// follow each other are particle ranges that follow each other: about
/// 12 runs per cell, where z-order keeps about half of the 27 together),
/// and the wall particle ranges of those cells, joined. An entry is found
/// the first time its cell holds fluid and then kept, as the grid and the
/// walls never change: no sort of 27 ranks per cell and substep (that and
/// reading 2 × 27 cell starts were 8 % of a dam-break step).
#[derive(Default)]
pub struct Around {
    /// Cell rank → 1 + index of its entry in `heads` (0: not found yet).
    at: Vec<u32>,
    /// Per entry: its first range in `runs`, its number of rank runs, then
    /// of wall ranges.
    heads: Vec<(u32, u16, u16)>,
    /// Rank runs `a..b` and wall particle ranges `a..b`.
    runs: Vec<(u32, u32)>,
}

impl Around {
    /// Ranges kept at most (8 bytes each): past this, the entries are
    /// dropped and found again for the cells that hold fluid now.
    const MAX_RUNS: usize = 1 << 24;

    /// Finds the entries of the cells of `cells` that hold particles and
    /// have none yet (`grid` and `boundary` must stay the same between calls).
    pub fn update(&mut self, grid: &Grid, cells: &CellIndex, boundary: &BoundarySet) {
        let nc = grid.cells();
        assert_eq!(cells.start.len(), nc + 1);
        if self.at.len() != nc || self.runs.len() > Self::MAX_RUNS {
            self.at.clear();
            self.at.resize(nc, 0);
            self.heads.clear();
            self.runs.clear();
        }
        let mut ranks = Vec::with_capacity(27);
        for c in 0..nc {
            if cells.start[c] == cells.start[c + 1] || self.at[c] != 0 {
                continue;
            }
            grid.around(c as u32, &mut ranks);
            ranks.sort_unstable();
            let first = self.runs.len();
            // Runs of consecutive ranks: each rank as the range r..r + 1, joined.
            join_ranges(ranks.iter().map(|&r| (r, r + 1)), |a, b| {
                self.runs.push((a, b))
            });
            let nf = self.runs.len() - first;
            let wall = &boundary.cells.start;
            join_ranges(
                ranks
                    .iter()
                    .map(|&r| (wall[r as usize], wall[r as usize + 1])),
                |a, b| self.runs.push((a, b)),
            );
            let nb = self.runs.len() - first - nf;
            self.heads.push((first as u32, nf as u16, nb as u16));
            self.at[c] = self.heads.len() as u32;
        }
    }

    /// The rank runs and wall ranges around cell `c` (found by [`Around::update`]).
    #[inline(always)]
    fn of(&self, c: u32) -> (Ranges<'_>, Ranges<'_>) {
        let e = self.at[c as usize];
        assert!(
            e != 0,
            "cell {c} has no neighbourhood: Around::update first"
        );
        let (first, nf, nb) = self.heads[e as usize - 1];
        let (f, m) = (first as usize, first as usize + nf as usize);
        (&self.runs[f..m], &self.runs[m..m + nb as usize])
    }
}

/// The candidate buffers of [`build_chunk`], kept per thread from chunk to
/// chunk and substep to substep. Grown afresh for every chunk, they cost
/// ~70 allocations a chunk, 2 % of a dam-break run in malloc and realloc.
#[derive(Default)]
struct Scratch {
    fc: Candidates,
    bc: Candidates,
    hits: [simd::Hits; 2],
    fruns: Vec<(u32, u32)>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::default();
}

/// One chunk of [`build_lists`], with `L`'s vector loops (unless
/// [`simd::Scalar`]: the scalar reference path). Safe to call only where
/// the CPU runs `L`'s instruction set, which the callers check.
#[inline(always)]
fn build_chunk<L: Lanes>(
    cx: &BuildCx<'_>,
    ch: &mut Chunk,
    out: &mut [Local],
    mut vout: Option<&mut [Vec3]>,
    scratch: &mut Scratch,
) {
    let vector = L::VECTOR;
    let BuildCx {
        around,
        cells,
        x,
        xs,
        boundary,
        kernel,
        volume,
        wall_weight,
        h2,
        cf,
        cw,
        kw,
        dt,
    } = *cx;
    let Scratch {
        fc,
        bc,
        hits,
        fruns,
    } = scratch;
    // The candidates' index range: from the first run of the first cell
    // with particles to the last run of the last.
    let (mut lo, mut hi) = (u32::MAX, 0);
    for c in ch.cell_begin..ch.cell_end {
        if cells.start[c as usize] == cells.start[c as usize + 1] {
            continue;
        }
        let (ranks, _) = around.of(c);
        if let (Some(a), Some(b)) = (ranks.first(), ranks.last()) {
            lo = lo.min(cells.start[a.0 as usize]);
            hi = hi.max(cells.start[b.1 as usize]);
        }
    }
    ch.clear(lo.min(hi), hi);
    ch.offsets.push(0);
    for c in ch.cell_begin..ch.cell_end {
        let (p0, p1) = (
            cells.start[c as usize] as usize,
            cells.start[c as usize + 1] as usize,
        );
        if p0 == p1 {
            continue;
        }
        let (ranks, bruns) = around.of(c);
        // Runs of ranks are particle ranges; those that follow each other
        // in memory (empty cells in between join too) are copied as one.
        let start = &cells.start;
        let ranges = ranks
            .iter()
            .map(|&(a, b)| (start[a as usize], start[b as usize]));
        fc.clear();
        bc.clear();
        fruns.clear();
        if vector {
            join_ranges(ranges, |a, b| fruns.push((a, b)));
            // SAFETY: the instruction set checked by the caller; Soa arrays are padded.
            unsafe {
                fc.gather::<L>(xs, fruns);
                bc.gather::<L>(&boundary.soa, bruns);
                // Only candidates within h of the cell's particles' bounding
                // box can be neighbours of any of them: about a third of
                // the 27 cells' worth where the particles sit as a lattice.
                let (lo, hi) = x[p0..p1]
                    .iter()
                    .fold((x[p0], x[p0]), |(l, h), p| (l.min(*p), h.max(*p)));
                fc.cull::<L>(lo, hi, h2);
                bc.cull::<L>(lo, hi, h2);
            }
        } else {
            join_ranges(ranges, |a, b| fc.extend(xs, a as usize..b as usize));
            for &(a, b) in bruns {
                bc.extend(&boundary.soa, a as usize..b as usize);
            }
        }
        for h in hits.iter_mut() {
            h.reserve(fc.x.len().max(bc.x.len()));
        }
        // Vector loops: particle i's filter runs before particle i − 1's
        // kernel sums (two hit buffers), so the sums never load hits that
        // the filter has only just stored: a load spanning several recent
        // stores waits until all of them reach the cache (7 % of the build).
        if vector {
            // One call site each, so they inline (one more turn to finish the last).
            let mut pending: Option<(usize, usize)> = None;
            for i in p0..=p1 {
                // SAFETY: the instruction set checked by the caller; `hits`
                // reserved above.
                let next = (i < p1)
                    .then(|| unsafe { select_fluid::<L>(i, x[i], h2, fc, &mut hits[i & 1], ch) });
                if let Some((j, mj)) = pending.take() {
                    let warm = vout.is_some().then(|| (kw, kw[j]));
                    // SAFETY: as for the filter; hit indices are particles, inside `kw`.
                    let sums = unsafe {
                        finish_sums::<L>(
                            x[j],
                            mj,
                            h2,
                            bc,
                            &mut hits[j & 1],
                            cf,
                            cw,
                            ch,
                            warm,
                            wall_weight,
                        )
                    };
                    record::<L>(j, sums, ch, out, vout.as_deref_mut(), kw, dt);
                }
                pending = next.map(|m| (i, m));
            }
            continue;
        }
        for i in p0..p1 {
            let xi = x[i];
            let mut rho = kernel.w0() * volume;
            let mut gsum = Vec3::ZERO;
            let mut sq = 0.0f32;
            // The warm start's Σ_j (k_i + k_j) V_j ∇W_ij, from the gradients
            // in single precision as the AVX2 sums take it.
            let mut pw = Vec3::ZERO;
            let ki = if vout.is_some() { kw[i] } else { 0.0 };
            let m = fc.select(xi, h2);
            let mut c = 0;
            for &k in &fc.sel[..m] {
                let j = fc.idx[k as usize];
                if j as usize == i {
                    continue;
                }
                let d = xi - x[j as usize];
                let (w, gr) = kernel.w_and_grad_over_r(d.length());
                rho += volume * w;
                let gs = volume * gr;
                let g = d * gs;
                gsum += g;
                sq += g.length_squared();
                if vout.is_some() {
                    pw += g * (ki + kw[j as usize]);
                }
                ch.push_pair(
                    j,
                    g,
                    if gs != 0.0 {
                        1.0 / (gs * (d.length_squared() + VISCOSITY_EPS * h2))
                    } else {
                        0.0
                    },
                );
                c += 1;
            }
            let mut gb = Vec3::ZERO;
            let m = bc.select(xi, h2);
            for &k in &bc.sel[..m] {
                let d = xi - boundary.x[bc.idx[k as usize] as usize];
                let (w, gr) = kernel.w_and_grad_over_r(d.length());
                rho += boundary.volume * w;
                gb += d * (boundary.volume * gr);
            }
            let sums = (
                rho,
                gsum,
                sq,
                c as u32,
                gb,
                wall_count(m, wall_weight),
                Some(pw),
            );
            record::<L>(i, sums, ch, out, vout.as_deref_mut(), kw, dt);
        }
    }
}

/// Ends particle i's list in [`build_chunk`] and stores what it found
/// (`sums`, see [`Sums`]); applies the warm start if `vout` (its fluid sum
/// over the finished list where the sums did not find it).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn record<L: Lanes>(
    i: usize,
    sums: Sums,
    ch: &mut Chunk,
    out: &mut [Local],
    vout: Option<&mut [Vec3]>,
    kw: &[f32],
    dt: f32,
) {
    let (rho, gsum, sq, count, gb, nb, pw) = sums;
    let end = ch.offsets[i - ch.begin] + count;
    ch.offsets.push(end);
    // Own-stiffness response of the density to a_i = −k_i(Σ_j g_ij + 2 g_b)
    // (walls mirror the pressure, see `pressure`).
    let e = rho as f64 - 1.0;
    ch.compression += e.max(0.0);
    ch.compression_max = ch.compression_max.max(e);
    let denom = (gsum + 2.0 * gb).dot(gsum + gb) + sq;
    out[i - ch.begin] = Local {
        grad_f: gsum,
        density: rho,
        grad_b: gb,
        alpha: if denom > 1e-6 { 1.0 / denom } else { 0.0 },
        count,
        count_all: count + nb,
    };
    if let Some(vo) = vout {
        let ki = kw[i];
        // SAFETY: the instruction set checked by `build_chunk`'s caller;
        // list indices are particles of `kw`.
        let fluid = pw.unwrap_or_else(|| unsafe { L::pressure_sum(ch.of(i), kw, ki) });
        let a = gb * (2.0 * ki) + fluid;
        vo[i - ch.begin] -= a * dt;
    }
}

/// [`build_chunk`] compiled for AVX-512 as a whole, so the filter, the
/// kernel sums and the short copies inline (no call per particle or run).
///
/// # Safety
/// AVX-512F and POPCNT (see `simd::isa`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,popcnt")]
unsafe fn build_chunk_avx512(
    cx: &BuildCx<'_>,
    ch: &mut Chunk,
    out: &mut [Local],
    vout: Option<&mut [Vec3]>,
    scratch: &mut Scratch,
) {
    build_chunk::<simd::Avx512>(cx, ch, out, vout, scratch)
}

/// [`build_chunk`] compiled for AVX2 as a whole (see [`build_chunk_avx512`]).
///
/// # Safety
/// AVX2, FMA, F16C and POPCNT (see `simd::isa`).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,f16c,popcnt")]
unsafe fn build_chunk_avx2(
    cx: &BuildCx<'_>,
    ch: &mut Chunk,
    out: &mut [Local],
    vout: Option<&mut [Vec3]>,
    scratch: &mut Scratch,
) {
    build_chunk::<simd::Avx2>(cx, ch, out, vout, scratch)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn morton_interleaves_bits() {
        assert_eq!(morton(1, 0, 0), 1);
        assert_eq!(morton(0, 1, 0), 2);
        assert_eq!(morton(0, 0, 1), 4);
        assert_eq!(morton(3, 3, 3), 63);
    }

    /// Pseudo-random numbers in [0, 1) (a fixed LCG).
    fn lcg(mut s: u64) -> impl FnMut() -> f32 {
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    /// The points `x` sorted into cells of `h` over the unit box and their
    /// lists built with walls `wall` (volume `wall_volume`) and the
    /// particle volume at spacing h/2, as the solver has it.
    fn built(
        x: &[Vec3],
        wall: Vec<Vec3>,
        wall_volume: f32,
        h: f32,
    ) -> (Vec<Vec3>, Vec<Chunk>, Vec<Local>, BoundarySet) {
        built_warm(x, wall, wall_volume, h, None)
    }

    /// [`built`], applying the warm start `warm` as the lists are built
    /// (its k and v index the sorted order).
    fn built_warm(
        x: &[Vec3],
        wall: Vec<Vec3>,
        wall_volume: f32,
        h: f32,
        warm: Option<WarmStart<'_>>,
    ) -> (Vec<Vec3>, Vec<Chunk>, Vec<Local>, BoundarySet) {
        let grid = Grid::new(DVec3::ZERO, DVec3::ONE, h as f64);
        let (mut keys, mut cells, mut perm) = (Vec::new(), CellIndex::default(), Vec::new());
        sort_by_cell(&grid, x, &mut keys, &mut cells, &mut perm);
        let xs: Vec<Vec3> = perm.iter().map(|&p| x[p as usize]).collect();
        let mut chunks = Vec::new();
        make_chunks(&cells, &mut chunks);
        assert_eq!(chunks.last().unwrap().end, xs.len());
        let boundary = BoundarySet::new(&grid, wall, wall_volume);
        let mut local = vec![Local::default(); xs.len()];
        let mut around = Around::default();
        around.update(&grid, &cells, &boundary);
        build_lists(
            &around,
            &cells,
            &xs,
            &Soa::new(&xs),
            &boundary,
            &CubicSpline::new(h),
            h * h * h / 8.0,
            &mut chunks,
            &mut local,
            warm,
        );
        (xs, chunks, local, boundary)
    }

    /// A wall neighbour counts in `count_all` by its volume over the fluid
    /// particle's: over walls at half the fluid's spacing (8 × the particles,
    /// an eighth of the volume each) a fluid particle's count is about what
    /// it is over walls at the fluid's spacing.
    #[test]
    fn wall_neighbours_count_by_volume() {
        let (h, s) = (0.05f32, 0.025f32);
        let lattice = |d: f32, z0: f32, z1: f32| {
            let n = (0.2 / d) as i32;
            let mut p = vec![];
            for k in 0..((z1 - z0) / d).round() as i32 {
                for j in 0..n {
                    for i in 0..n {
                        let c = |a: i32| 0.4 + (a as f32 + 0.5) * d;
                        p.push(Vec3::new(c(i), c(j), z0 + (k as f32 + 0.5) * d));
                    }
                }
            }
            p
        };
        let fluid = lattice(s, 0.5, 0.5 + 2.0 * h);
        // The fluid particle nearest the middle of the bottom layer.
        let probe = Vec3::new(0.4 + 4.5 * s, 0.4 + 4.5 * s, 0.5 + 0.5 * s);
        let walls = |d: f32| {
            let (xs, _, local, _) = built(&fluid, lattice(d, 0.5 - h - d, 0.5), d * d * d, h);
            let i = xs
                .iter()
                .position(|p| (*p - probe).length() < 1e-6)
                .unwrap();
            (local[i].count, local[i].count_all)
        };
        let (coarse, fine) = (walls(s), walls(0.5 * s));
        assert_eq!(coarse.0, fine.0);
        let (wc, wf) = (coarse.1 - coarse.0, fine.1 - fine.0);
        // 9 and 11 at h = 2 spacings (the coarse lattice's sums are not the
        // continuum's); counted by number, the finer walls would give 8 ×.
        assert!(
            wc > 0 && (wf as f32 - wc as f32).abs() <= 0.25 * wc as f32,
            "walls count {wc} at the spacing, {wf} at half"
        );
    }

    #[test]
    fn wide_and_narrow_lists_match_brute_force() {
        // 150,000 points: chunks at the z-order seams (z = 1/2 above all)
        // have candidates more than 65,536 indices apart and keep whole
        // indices; the others 16-bit offsets. Both must give the same lists.
        let mut rnd = lcg(777);
        let x: Vec<Vec3> = (0..150_000)
            .map(|_| Vec3::new(rnd(), rnd(), rnd()))
            .collect();
        let h = 0.02;
        let (xs, chunks, _, _) = built(&x, vec![Vec3::splat(0.5)], 1e-6, h);
        let wide = chunks.iter().filter(|c| !c.narrow).count();
        assert!(
            wide > 0 && wide < chunks.len(),
            "{wide} of {} chunks wide",
            chunks.len()
        );
        let mut checked = [0usize; 2];
        // A velocity field, for the vector passes' reading of both kinds.
        let v: Vec<Vec3> = xs.iter().map(|p| Vec3::new(p.y, -p.x, p.z * p.z)).collect();
        for ch in &chunks {
            for i in (ch.begin..ch.end).step_by(41) {
                let p = ch.of(i);
                // SAFETY (both): the instruction set detected; indices are particles of v.
                #[cfg(target_arch = "x86_64")]
                let vector = match simd::isa() {
                    simd::Isa::Avx512 => Some(unsafe { simd::Avx512::density_rate(p, &v, v[i]) }),
                    simd::Isa::Avx2 => Some(unsafe { simd::Avx2::density_rate(p, &v, v[i]) }),
                    simd::Isa::Scalar => None,
                };
                #[cfg(not(target_arch = "x86_64"))]
                let vector: Option<f32> = None;
                if let Some(got) = vector {
                    let (mut want, mut scale) = (0.0f32, 0.0f32);
                    for k in 0..p.len() {
                        let (j, g) = p.get(k);
                        want += (v[i] - v[j]).dot(g);
                        scale += ((v[i] - v[j]) * g).abs().element_sum();
                    }
                    assert!(
                        (got - want).abs() <= 1e-5 * scale.max(1e-30),
                        "particle {i}: rate {got} vs {want} (narrow: {})",
                        ch.narrow
                    );
                }
                let mut got: Vec<usize> = (0..p.len()).map(|k| p.index(k)).collect();
                got.sort();
                let want: Vec<usize> = (0..xs.len())
                    .filter(|&j| j != i && (xs[i] - xs[j]).length_squared() < h * h)
                    .collect();
                assert_eq!(got, want, "particle {i} (narrow: {})", ch.narrow);
                checked[ch.narrow as usize] += 1;
            }
        }
        assert!(checked[0] > 20 && checked[1] > 1000, "{checked:?}");
    }

    /// The pass sums of every vector instruction set this CPU runs (AVX-512,
    /// AVX2) against the scalar reference loops, on the same lists, both
    /// index kinds: the density rate, the pressure sum and the viscosity
    /// pass's three sums (its viscosity term against c_ij times v_ij·g).
    #[test]
    fn vector_pass_sums_match_the_scalar_loops() {
        use simd::{Avx2, Avx512, Isa, Scalar};
        let mut rnd = lcg(4242);
        let x: Vec<Vec3> = (0..150_000)
            .map(|_| Vec3::new(rnd(), rnd(), rnd()))
            .collect();
        let h = 0.02;
        let (xs, chunks, _, _) = built(&x, vec![Vec3::splat(0.5)], 1e-6, h);
        let v: Vec<Vec3> = xs
            .iter()
            .map(|p| Vec3::new(p.y, -p.x, p.z * p.z) + Vec3::splat(rnd() - 0.5))
            .collect();
        let k: Vec<f32> = (0..xs.len()).map(|_| rnd() * 10.0).collect();
        let isas: Vec<Isa> = [Isa::Avx512, Isa::Avx2]
            .into_iter()
            .filter(|&i| {
                #[cfg(target_arch = "x86_64")]
                return matches!((i, simd::isa()), (_, Isa::Avx512) | (Isa::Avx2, Isa::Avx2));
                #[cfg(not(target_arch = "x86_64"))]
                return false;
            })
            .collect();
        let close =
            |a: Vec3, b: Vec3, scale: f32| (a - b).abs().max_element() <= 1e-5 * scale.max(1e-30);
        let (mut checked, mut at_end) = ([0usize; 2], 0);
        for ch in &chunks {
            for i in (ch.begin..ch.end).step_by(23) {
                let p = ch.of(i);
                // SAFETY: the scalar loops need no instruction set; indices are particles of v, k.
                let (rate, pres) = unsafe {
                    (
                        Scalar::density_rate(p, &v, v[i]),
                        Scalar::pressure_sum(p, &k, k[i]),
                    )
                };
                let (mut visc, mut rscale, mut pscale, mut vscale) = (Vec3::ZERO, 0.0, 0.0, 0.0);
                for n in 0..p.len() {
                    let (j, g) = p.get(n);
                    let vg = (v[i] - v[j]).dot(g);
                    visc += g * (vg * p.cv[n].to_f32());
                    rscale += ((v[i] - v[j]) * g).abs().element_sum();
                    pscale += (g * (k[i] + k[j])).abs().max_element();
                    vscale += (g * (vg * p.cv[n].to_f32())).abs().max_element();
                }
                for &isa in &isas {
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: the instruction set checked above; indices are particles of v, k.
                    let got = unsafe {
                        match isa {
                            Isa::Avx512 => (
                                Avx512::density_rate(p, &v, v[i]),
                                Avx512::pressure_sum(p, &k, k[i]),
                                Avx512::viscosity_sum(p, &v, &k, v[i], k[i]),
                            ),
                            _ => (
                                Avx2::density_rate(p, &v, v[i]),
                                Avx2::pressure_sum(p, &k, k[i]),
                                Avx2::viscosity_sum(p, &v, &k, v[i], k[i]),
                            ),
                        }
                    };
                    #[cfg(not(target_arch = "x86_64"))]
                    let got: (f32, Vec3, (Vec3, Vec3, f32)) = unreachable!();
                    let (r, ps, (av, ap, ar)) = got;
                    let at = format!("particle {i}, {isa:?}, narrow {}", ch.narrow);
                    assert!(
                        (r - rate).abs() <= 1e-5 * rscale.max(1e-30),
                        "{at}: rate {r} vs {rate}"
                    );
                    assert!(
                        (ar - rate).abs() <= 1e-5 * rscale.max(1e-30),
                        "{at}: rate {ar} vs {rate}"
                    );
                    assert!(close(ps, pres, pscale), "{at}: pressure {ps} vs {pres}");
                    assert!(close(ap, pres, pscale), "{at}: pressure {ap} vs {pres}");
                    assert!(close(av, visc, vscale), "{at}: viscosity {av} vs {visc}");
                    checked[ch.narrow as usize] += 1;
                    // Lists reaching the last particle take the gathers on AVX2.
                    at_end += (p.hi as usize >= v.len()) as usize;
                }
            }
        }
        // Both index kinds, for each vector set (none on a CPU without one),
        // and lists read by gathers as well as by rows.
        assert!(
            isas.is_empty() || (checked[0] > 20 && checked[1] > 1000 && at_end > 10),
            "{checked:?}, {at_end} at the end"
        );
    }

    /// The warm start the list build applies (fused into its kernel sums on
    /// AVX2, from single-precision gradients) against the pressure pass
    /// applying the same stiffness over the finished lists afterwards.
    #[test]
    fn fused_warm_start_matches_the_pressure_pass() {
        let mut rnd = lcg(2024);
        let x: Vec<Vec3> = (0..6000).map(|_| Vec3::new(rnd(), rnd(), rnd())).collect();
        let wall: Vec<Vec3> = (0..2000).map(|_| Vec3::new(rnd(), rnd(), 0.02)).collect();
        let h = 0.08;
        let (xs, chunks, local, _) = built(&x, wall.clone(), 1e-4, h);
        let n = xs.len();
        let k: Vec<f32> = (0..n).map(|_| rnd() * 10.0).collect();
        let v0: Vec<Vec3> = (0..n)
            .map(|_| Vec3::new(rnd(), rnd(), rnd()) - 0.5)
            .collect();
        let dt = 0.002;
        // Reference: the lists as built, then the pressure pass.
        let mut want = v0.clone();
        super::super::pressure::apply_pressure(&chunks, &local, &k, &mut want, dt, None);
        // The build again (the same sorted order), with the warm start fused.
        let mut got = v0.clone();
        let warm = WarmStart {
            k: &k,
            v: &mut got,
            dt,
        };
        let (xs2, chunks2, _, _) = built_warm(&x, wall, 1e-4, h, Some(warm));
        assert_eq!(xs2, xs);
        assert_eq!(chunks2.len(), chunks.len());
        let (mut worst, mut moved) = (0.0f32, 0.0f32);
        for ch in &chunks {
            for i in ch.begin..ch.end {
                let p = ch.of(i);
                // Σ |terms| · dt: the scale of the rounding of each term.
                let mut scale = local[i].grad_b.abs().max_element() * 2.0 * k[i];
                for m in 0..p.len() {
                    let (j, g) = p.get(m);
                    scale += (g * (k[i] + k[j])).abs().max_element();
                }
                let off = (got[i] - want[i]).abs().max_element() / (scale * dt).max(1e-30);
                worst = worst.max(off);
                moved = moved.max((got[i] - v0[i]).abs().max_element());
            }
        }
        assert!(
            moved > 1e-3,
            "the warm start changed v by at most {moved} m/s"
        );
        // Half-precision gradients in the pass: each term rounds by up to 2⁻¹¹.
        assert!(
            worst < 1e-3,
            "fused warm start off by {worst} of its terms' scale"
        );
    }

    #[test]
    // `i` is a particle index, the lists' key as well as `local`'s.
    #[allow(clippy::needless_range_loop)]
    fn lists_match_brute_force() {
        let mut rnd = lcg(12345);
        let x: Vec<Vec3> = (0..3000).map(|_| Vec3::new(rnd(), rnd(), rnd())).collect();
        // Wall particles on two faces of the box, some cells holding both.
        let wall: Vec<Vec3> = (0..2000)
            .map(|n| {
                let (a, b) = (rnd(), rnd());
                if n % 2 == 0 {
                    Vec3::new(a, b, 0.02)
                } else {
                    Vec3::new(0.97, a, b)
                }
            })
            .collect();
        let h = 0.08;
        let (xs, chunks, local, boundary) = built(&x, wall, 1e-4, h);
        let k = CubicSpline::new(h);
        let volume = h * h * h / 8.0;
        let near = |p: &[Vec3], i: usize| -> Vec<u32> {
            (0..p.len() as u32)
                .filter(|&j| (xs[i] - p[j as usize]).length_squared() < h * h)
                .collect()
        };
        // Stored pair gradients: V ∇W_ij to half precision, antisymmetric exactly.
        let mut g_of = std::collections::HashMap::new();
        let mut worst = 0.0f64;
        for ch in &chunks {
            for i in ch.begin..ch.end {
                let p = ch.of(i);
                for n in 0..p.len() {
                    let (j, g) = p.get(n);
                    let d = xs[i] - xs[j];
                    let want = d * (volume * k.grad_over_r(d.length()));
                    worst = worst.max(((g - want).length() / want.length().max(1e-3)) as f64);
                    g_of.insert((i, j), g);
                }
            }
        }
        assert!(worst < 2e-3, "gradient off by {worst} (relative)");
        for (&(i, j), &g) in &g_of {
            assert_eq!(g_of[&(j, i)], -g, "pair {i} {j}");
        }
        let mut walls_seen = 0;
        for ch in &chunks {
            for i in ch.begin..ch.end {
                let p = ch.of(i);
                let mut got: Vec<u32> = (0..p.len()).map(|k| p.index(k) as u32).collect();
                got.sort();
                let want: Vec<u32> = near(&xs, i)
                    .into_iter()
                    .filter(|&j| j as usize != i)
                    .collect();
                assert_eq!(got, want, "particle {i}");
                assert_eq!(local[i].count as usize, want.len());
                let walls = near(&boundary.x, i).len();
                // Each counted at its volume over the fluid particle's.
                let weighted = (walls as f32 * (boundary.volume / volume)).round();
                assert_eq!(
                    local[i].count_all - local[i].count,
                    weighted as u32,
                    "particle {i}"
                );
                walls_seen += walls;
            }
        }
        assert!(
            walls_seen > 1000,
            "{walls_seen} wall pairs: the test should see walls"
        );
    }
}
