//! The C ABI between the engine and plugin libraries, version [`ABI_VERSION`].
//!
//! Rust has no stable ABI, so nothing Rust-specific crosses the boundary:
//! only `extern "C"` functions and `#[repr(C)]` data defined here. Both
//! sides compile this same module (the SDK re-exports it), and the version
//! number says which layout a library was built with.
//!
//! A library exports two symbols:
//! - [`HEADER_SYMBOL`], a static [`PluginHeader`] the engine reads *before
//!   calling anything*: magic, ABI version (the first two fields keep their
//!   place in every version), panic strategy, SDK version;
//! - [`ENTRY_SYMBOL`], `extern "C" fn(*const FfHost) -> *const FfPlugin`,
//!   called once the header checks pass.
//!
//! Stream values cross as borrowed views ([`FfStream`]): the producer keeps
//! ownership and the view is valid only during the call it is passed to.
//! Errors and outputs travel through host callbacks ([`FfErrorSink`],
//! [`FfEmitter`]) so that no allocation is ever freed by the other side.

use std::ffi::c_void;
use std::marker::PhantomData;

use glam::Vec3;

use crate::stream::{
    FieldSource, Image, Magnets, Mesh, Metrics, Particles, ScalarField, SourceKind, Stream,
    StreamType, VectorField,
};

/// Version of this ABI. Bump it on any change to a type or function here.
pub const ABI_VERSION: u32 = 1;
/// First bytes of every [`PluginHeader`].
pub const MAGIC: [u8; 8] = *b"FFPLUGIN";
/// Name of the exported [`PluginHeader`] static (NUL-terminated).
pub const HEADER_SYMBOL: &[u8] = b"FERROFLOW_PLUGIN_HEADER\0";
/// Name of the exported entry function (NUL-terminated).
pub const ENTRY_SYMBOL: &[u8] = b"ferroflow_plugin_entry\0";
/// Version of the SDK/engine sources this module belongs to.
pub const SDK_VERSION: &str = env!("CARGO_PKG_VERSION");

/// Status returned by plugin functions.
pub const STATUS_OK: u32 = 0;
/// The call failed; details were passed to the [`FfErrorSink`].
pub const STATUS_ERROR: u32 = 1;

/// Error kinds passed to [`FfErrorSink::set`].
pub mod error_kind {
    /// Anything else (`detail` unused).
    pub const FAILED: u32 = 0;
    /// A parameter value refused at build time (`detail` = dotted path).
    pub const PARAM: u32 = 1;
    /// An input value the node cannot use (`detail` = port).
    pub const INPUT: u32 = 2;
    /// A file operation failed (`detail` = context naming the file).
    pub const IO: u32 = 3;
    /// The plugin panicked (`message` = panic message and place).
    pub const PANIC: u32 = 4;
}

/// Log levels passed to [`FfHost::log`] (0 = off).
pub mod log_level {
    /// Nothing is logged.
    pub const OFF: u32 = 0;
    /// `error!`.
    pub const ERROR: u32 = 1;
    /// `warn!`.
    pub const WARN: u32 = 2;
    /// `info!`.
    pub const INFO: u32 = 3;
    /// `debug!`.
    pub const DEBUG: u32 = 4;
    /// `trace!`.
    pub const TRACE: u32 = 5;
}

/// A borrowed UTF-8 string.
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfStr {
    /// First byte (may dangle when `len == 0`).
    pub ptr: *const u8,
    /// Length in bytes.
    pub len: usize,
}

impl FfStr {
    /// A view of `s` (valid as long as `s`).
    pub const fn new(s: &str) -> FfStr {
        FfStr {
            ptr: s.as_ptr(),
            len: s.len(),
        }
    }

    /// The string, with invalid UTF-8 replaced.
    ///
    /// # Safety
    /// `ptr..ptr+len` must be readable for `'a` (or `len == 0`).
    pub unsafe fn to_str_lossy<'a>(self) -> std::borrow::Cow<'a, str> {
        // SAFETY: forwarded to the caller.
        String::from_utf8_lossy(unsafe { slice(self.ptr, self.len) })
    }

    /// The string, if it is valid UTF-8.
    ///
    /// # Safety
    /// As [`FfStr::to_str_lossy`].
    pub unsafe fn to_str<'a>(self) -> Result<&'a str, std::str::Utf8Error> {
        // SAFETY: forwarded to the caller.
        std::str::from_utf8(unsafe { slice(self.ptr, self.len) })
    }
}

/// A borrowed array.
#[repr(C)]
#[derive(Debug)]
pub struct FfSlice<T> {
    /// First element (may dangle when `len == 0`).
    pub ptr: *const T,
    /// Number of elements.
    pub len: usize,
}

impl<T> Clone for FfSlice<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for FfSlice<T> {}

impl<T> FfSlice<T> {
    /// A view of `s`.
    pub fn new(s: &[T]) -> FfSlice<T> {
        FfSlice {
            ptr: s.as_ptr(),
            len: s.len(),
        }
    }

    /// The elements.
    ///
    /// # Safety
    /// `len` initialized elements must be readable at `ptr` for `'a` (or `len == 0`).
    pub unsafe fn as_slice<'a>(self) -> &'a [T] {
        // SAFETY: forwarded to the caller.
        unsafe { slice(self.ptr, self.len) }
    }
}

/// `ptr..ptr+len` as a slice; empty for a null pointer or zero length.
unsafe fn slice<'a, T>(ptr: *const T, len: usize) -> &'a [T] {
    if len == 0 || ptr.is_null() {
        &[]
    } else {
        // SAFETY: the caller guarantees `len` readable elements at `ptr`.
        unsafe { std::slice::from_raw_parts(ptr, len) }
    }
}

/// A 3-vector of f32 (metres, A/m, ...), laid out like `glam::Vec3`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FfVec3 {
    /// x.
    pub x: f32,
    /// y.
    pub y: f32,
    /// z.
    pub z: f32,
}

// `glam::Vec3` is `#[repr(C)] { x, y, z: f32 }`; slices are reinterpreted.
const _: () = assert!(std::mem::size_of::<Vec3>() == std::mem::size_of::<FfVec3>());
const _: () = assert!(std::mem::align_of::<Vec3>() == std::mem::align_of::<FfVec3>());

impl From<Vec3> for FfVec3 {
    fn from(v: Vec3) -> Self {
        FfVec3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}
impl From<FfVec3> for Vec3 {
    fn from(v: FfVec3) -> Self {
        Vec3::new(v.x, v.y, v.z)
    }
}

fn vecs(v: &[Vec3]) -> FfSlice<FfVec3> {
    FfSlice {
        ptr: v.as_ptr().cast(),
        len: v.len(),
    }
}

/// # Safety
/// As [`FfSlice::as_slice`].
unsafe fn as_vecs<'a>(s: FfSlice<FfVec3>) -> &'a [Vec3] {
    // SAFETY: FfVec3 and Vec3 have the same layout (asserted above).
    unsafe { slice(s.ptr.cast::<Vec3>(), s.len) }
}

/// View of [`Particles`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfParticles {
    /// Positions, m.
    pub positions: FfSlice<FfVec3>,
    /// Velocities, m/s (same length as positions).
    pub velocities: FfSlice<FfVec3>,
    /// Densities, kg/m³ (empty or same length).
    pub densities: FfSlice<f32>,
    /// Pressures, Pa (empty or same length).
    pub pressures: FfSlice<f32>,
    /// Initial spacing, m.
    pub spacing: f32,
    /// Particle mass, kg.
    pub mass: f32,
}

/// View of [`ScalarField`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfScalarField {
    /// Field name.
    pub name: FfStr,
    /// Positions, m.
    pub positions: FfSlice<FfVec3>,
    /// Values.
    pub values: FfSlice<f32>,
}

/// View of [`VectorField`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfVectorField {
    /// Field name.
    pub name: FfStr,
    /// Positions, m.
    pub positions: FfSlice<FfVec3>,
    /// Values.
    pub values: FfSlice<FfVec3>,
}

/// View of one [`FieldSource`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfFieldSource {
    /// 0 dipole, 1 uniform, 2 coil.
    pub kind: u32,
    /// Display name.
    pub label: FfStr,
    /// Centre, m.
    pub position: FfVec3,
    /// Dipole-equivalent moment, A·m².
    pub moment: FfVec3,
    /// Uniform field, A/m.
    pub field: FfVec3,
    /// Length along the axis, m.
    pub length: f32,
    /// Radius, m.
    pub radius: f32,
}

/// View of [`Magnets`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfMagnets {
    /// The sources.
    pub sources: FfSlice<FfFieldSource>,
}

/// View of [`Mesh`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfMesh {
    /// Vertices, m.
    pub vertices: FfSlice<FfVec3>,
    /// Unit normals (empty or one per vertex).
    pub normals: FfSlice<FfVec3>,
    /// Triangles as vertex indices.
    pub triangles: FfSlice<[u32; 3]>,
}

/// View of [`Image`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width * height * 3` bytes, RGB.
    pub rgb: FfSlice<u8>,
}

/// One named value of [`Metrics`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfMetric {
    /// Name.
    pub name: FfStr,
    /// Value.
    pub value: f64,
}

/// View of [`Metrics`].
#[repr(C)]
#[derive(Clone, Copy, Debug)]
pub struct FfMetrics {
    /// The values, in order.
    pub values: FfSlice<FfMetric>,
}

/// The payload of an [`FfStream`], selected by its `kind`.
#[repr(C)]
#[derive(Clone, Copy)]
pub union FfStreamData {
    /// kind 0.
    pub particles: FfParticles,
    /// kind 1.
    pub scalar_field: FfScalarField,
    /// kind 2.
    pub vector_field: FfVectorField,
    /// kind 3.
    pub magnets: FfMagnets,
    /// kind 4.
    pub mesh: FfMesh,
    /// kind 5.
    pub image: FfImage,
    /// kind 6.
    pub metrics: FfMetrics,
}

/// A borrowed stream value: a [`stream_type_code`] and its view.
#[repr(C)]
#[derive(Clone, Copy)]
pub struct FfStream {
    /// Which member of `data` is valid ([`stream_type_code`]).
    pub kind: u32,
    /// The view.
    pub data: FfStreamData,
}

/// The ABI code of a stream type (its index in [`StreamType::ALL`]).
pub fn stream_type_code(t: StreamType) -> u32 {
    StreamType::ALL.iter().position(|&x| x == t).unwrap_or(0) as u32
}

/// The stream type of an ABI code.
pub fn stream_type_from_code(code: u32) -> Option<StreamType> {
    StreamType::ALL.get(code as usize).copied()
}

fn source_kind_code(k: SourceKind) -> u32 {
    match k {
        SourceKind::Dipole => 0,
        SourceKind::Uniform => 1,
        SourceKind::Coil => 2,
    }
}

/// A view of a [`Stream`], with the small side tables it points into.
pub struct StreamView<'a> {
    raw: FfStream,
    _sources: Vec<FfFieldSource>,
    _metrics: Vec<FfMetric>,
    _borrow: PhantomData<&'a Stream>,
}

impl<'a> StreamView<'a> {
    /// Views `s` (no copy of its arrays).
    pub fn new(s: &'a Stream) -> StreamView<'a> {
        let mut sources = Vec::new();
        let mut metrics = Vec::new();
        let data = match s {
            Stream::Particles(p) => FfStreamData {
                particles: FfParticles {
                    positions: vecs(&p.positions),
                    velocities: vecs(&p.velocities),
                    densities: FfSlice::new(&p.densities),
                    pressures: FfSlice::new(&p.pressures),
                    spacing: p.spacing,
                    mass: p.mass,
                },
            },
            Stream::ScalarField(f) => FfStreamData {
                scalar_field: FfScalarField {
                    name: FfStr::new(&f.name),
                    positions: vecs(&f.positions),
                    values: FfSlice::new(&f.values),
                },
            },
            Stream::VectorField(f) => FfStreamData {
                vector_field: FfVectorField {
                    name: FfStr::new(&f.name),
                    positions: vecs(&f.positions),
                    values: vecs(&f.values),
                },
            },
            Stream::Magnets(m) => {
                sources = m
                    .sources
                    .iter()
                    .map(|s| FfFieldSource {
                        kind: source_kind_code(s.kind),
                        label: FfStr::new(&s.label),
                        position: s.position.into(),
                        moment: s.moment.into(),
                        field: s.field.into(),
                        length: s.length,
                        radius: s.radius,
                    })
                    .collect();
                FfStreamData {
                    magnets: FfMagnets {
                        sources: FfSlice::new(&sources),
                    },
                }
            }
            Stream::Mesh(m) => FfStreamData {
                mesh: FfMesh {
                    vertices: vecs(&m.vertices),
                    normals: vecs(&m.normals),
                    triangles: FfSlice::new(&m.triangles),
                },
            },
            Stream::Image(i) => FfStreamData {
                image: FfImage {
                    width: i.width,
                    height: i.height,
                    rgb: FfSlice::new(&i.rgb),
                },
            },
            Stream::Metrics(m) => {
                metrics = m
                    .values
                    .iter()
                    .map(|(n, v)| FfMetric {
                        name: FfStr::new(n),
                        value: *v,
                    })
                    .collect();
                FfStreamData {
                    metrics: FfMetrics {
                        values: FfSlice::new(&metrics),
                    },
                }
            }
        };
        StreamView {
            raw: FfStream {
                kind: stream_type_code(s.stream_type()),
                data,
            },
            _sources: sources,
            _metrics: metrics,
            _borrow: PhantomData,
        }
    }

    /// The raw view (valid while `self` lives).
    pub fn raw(&self) -> &FfStream {
        &self.raw
    }
}

/// Borrowed [`Particles`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticlesRef<'a> {
    /// Positions, m.
    pub positions: &'a [Vec3],
    /// Velocities, m/s.
    pub velocities: &'a [Vec3],
    /// Densities, kg/m³ (empty when not computed).
    pub densities: &'a [f32],
    /// Pressures, Pa (empty when not computed).
    pub pressures: &'a [f32],
    /// Initial spacing, m.
    pub spacing: f32,
    /// Particle mass, kg.
    pub mass: f32,
}

impl ParticlesRef<'_> {
    /// Number of particles.
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    /// An owned copy.
    pub fn to_owned(&self) -> Particles {
        Particles {
            positions: self.positions.to_vec(),
            velocities: self.velocities.to_vec(),
            densities: self.densities.to_vec(),
            pressures: self.pressures.to_vec(),
            spacing: self.spacing,
            mass: self.mass,
        }
    }
}

/// Borrowed [`ScalarField`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScalarFieldRef<'a> {
    /// Field name.
    pub name: &'a str,
    /// Positions, m.
    pub positions: &'a [Vec3],
    /// Values.
    pub values: &'a [f32],
}

/// Borrowed [`VectorField`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VectorFieldRef<'a> {
    /// Field name.
    pub name: &'a str,
    /// Positions, m.
    pub positions: &'a [Vec3],
    /// Values.
    pub values: &'a [Vec3],
}

/// Borrowed [`Mesh`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshRef<'a> {
    /// Vertices, m.
    pub vertices: &'a [Vec3],
    /// Unit normals (empty or one per vertex).
    pub normals: &'a [Vec3],
    /// Triangles.
    pub triangles: &'a [[u32; 3]],
}

/// Borrowed [`Image`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageRef<'a> {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// RGB bytes, rows from the top.
    pub rgb: &'a [u8],
}

/// A stream value seen through the ABI: large arrays borrowed, the small
/// magnets and metrics copied.
#[derive(Clone, Debug, PartialEq)]
pub enum StreamRef<'a> {
    /// See [`Particles`].
    Particles(ParticlesRef<'a>),
    /// See [`ScalarField`].
    ScalarField(ScalarFieldRef<'a>),
    /// See [`VectorField`].
    VectorField(VectorFieldRef<'a>),
    /// See [`Magnets`].
    Magnets(Magnets),
    /// See [`Mesh`].
    Mesh(MeshRef<'a>),
    /// See [`Image`].
    Image(ImageRef<'a>),
    /// See [`Metrics`].
    Metrics(Metrics),
}

impl StreamRef<'_> {
    /// The type of this value.
    pub fn stream_type(&self) -> StreamType {
        match self {
            StreamRef::Particles(_) => StreamType::Particles,
            StreamRef::ScalarField(_) => StreamType::ScalarField,
            StreamRef::VectorField(_) => StreamType::VectorField,
            StreamRef::Magnets(_) => StreamType::Magnets,
            StreamRef::Mesh(_) => StreamType::Mesh,
            StreamRef::Image(_) => StreamType::Image,
            StreamRef::Metrics(_) => StreamType::Metrics,
        }
    }

    /// An owned copy.
    pub fn to_stream(&self) -> Stream {
        match self {
            StreamRef::Particles(p) => Stream::Particles(p.to_owned()),
            StreamRef::ScalarField(f) => Stream::ScalarField(ScalarField {
                name: f.name.to_string(),
                positions: f.positions.to_vec(),
                values: f.values.to_vec(),
            }),
            StreamRef::VectorField(f) => Stream::VectorField(VectorField {
                name: f.name.to_string(),
                positions: f.positions.to_vec(),
                values: f.values.to_vec(),
            }),
            StreamRef::Magnets(m) => Stream::Magnets(m.clone()),
            StreamRef::Mesh(m) => Stream::Mesh(Mesh {
                vertices: m.vertices.to_vec(),
                normals: m.normals.to_vec(),
                triangles: m.triangles.to_vec(),
            }),
            StreamRef::Image(i) => Stream::Image(Image {
                width: i.width,
                height: i.height,
                rgb: i.rgb.to_vec(),
            }),
            StreamRef::Metrics(m) => Stream::Metrics(m.clone()),
        }
    }
}

impl FfStream {
    /// Reads the view, checking its kind and the consistency of its arrays
    /// (the other side is not trusted to get them right).
    ///
    /// # Safety
    /// Every pointer in the view must be valid for its length for `'a`,
    /// as the producer promises for the duration of the call.
    pub unsafe fn read<'a>(&self) -> Result<StreamRef<'a>, String> {
        let Some(ty) = stream_type_from_code(self.kind) else {
            return Err(format!("unknown stream kind code {}", self.kind));
        };
        let same = |what: &str, n: usize, len: usize, may_be_empty: bool| {
            if n == len || (may_be_empty && n == 0) {
                Ok(())
            } else {
                Err(format!(
                    "{ty}: `{what}` has {n} entries for {len} positions"
                ))
            }
        };
        // SAFETY (all unions and slices below): `kind` selects the valid
        // member; the caller guarantees the pointers.
        unsafe {
            Ok(match ty {
                StreamType::Particles => {
                    let p = self.data.particles;
                    let r = ParticlesRef {
                        positions: as_vecs(p.positions),
                        velocities: as_vecs(p.velocities),
                        densities: p.densities.as_slice(),
                        pressures: p.pressures.as_slice(),
                        spacing: p.spacing,
                        mass: p.mass,
                    };
                    let n = r.positions.len();
                    same("velocities", r.velocities.len(), n, false)?;
                    same("densities", r.densities.len(), n, true)?;
                    same("pressures", r.pressures.len(), n, true)?;
                    StreamRef::Particles(r)
                }
                StreamType::ScalarField => {
                    let f = self.data.scalar_field;
                    let r = ScalarFieldRef {
                        name: f.name.to_str().map_err(|e| format!("field name: {e}"))?,
                        positions: as_vecs(f.positions),
                        values: f.values.as_slice(),
                    };
                    same("values", r.values.len(), r.positions.len(), false)?;
                    StreamRef::ScalarField(r)
                }
                StreamType::VectorField => {
                    let f = self.data.vector_field;
                    let r = VectorFieldRef {
                        name: f.name.to_str().map_err(|e| format!("field name: {e}"))?,
                        positions: as_vecs(f.positions),
                        values: as_vecs(f.values),
                    };
                    same("values", r.values.len(), r.positions.len(), false)?;
                    StreamRef::VectorField(r)
                }
                StreamType::Magnets => {
                    let mut sources = Vec::new();
                    for s in self.data.magnets.sources.as_slice() {
                        let kind = match s.kind {
                            0 => SourceKind::Dipole,
                            1 => SourceKind::Uniform,
                            2 => SourceKind::Coil,
                            k => return Err(format!("magnets: unknown source kind code {k}")),
                        };
                        sources.push(FieldSource {
                            kind,
                            label: s.label.to_str_lossy().into_owned(),
                            position: s.position.into(),
                            moment: s.moment.into(),
                            field: s.field.into(),
                            length: s.length,
                            radius: s.radius,
                        });
                    }
                    StreamRef::Magnets(Magnets { sources })
                }
                StreamType::Mesh => {
                    let m = self.data.mesh;
                    let r = MeshRef {
                        vertices: as_vecs(m.vertices),
                        normals: as_vecs(m.normals),
                        triangles: m.triangles.as_slice(),
                    };
                    same("normals", r.normals.len(), r.vertices.len(), true)?;
                    let nv = r.vertices.len() as u64;
                    if let Some(t) = r
                        .triangles
                        .iter()
                        .find(|t| t.iter().any(|&i| i as u64 >= nv))
                    {
                        return Err(format!(
                            "mesh: triangle {t:?} refers past the {nv} vertices"
                        ));
                    }
                    StreamRef::Mesh(r)
                }
                StreamType::Image => {
                    let i = self.data.image;
                    let r = ImageRef {
                        width: i.width,
                        height: i.height,
                        rgb: i.rgb.as_slice(),
                    };
                    let want = r.width as u64 * r.height as u64 * 3;
                    if r.rgb.len() as u64 != want {
                        return Err(format!(
                            "image: {} bytes for {}x{} RGB (expected {want})",
                            r.rgb.len(),
                            r.width,
                            r.height
                        ));
                    }
                    StreamRef::Image(r)
                }
                StreamType::Metrics => {
                    let mut m = Metrics::default();
                    for v in self.data.metrics.values.as_slice() {
                        m.push(v.name.to_str_lossy().into_owned(), v.value);
                    }
                    StreamRef::Metrics(m)
                }
            })
        }
    }
}

/// The static every plugin exports as [`HEADER_SYMBOL`]. `magic` and
/// `abi_version` come first in every ABI version, so any engine can read
/// them from any plugin and refuse a mismatch before touching the rest.
#[repr(C)]
#[derive(Debug)]
pub struct PluginHeader {
    /// [`MAGIC`].
    pub magic: [u8; 8],
    /// [`ABI_VERSION`] the library was built with.
    pub abi_version: u32,
    /// 1 when the library unwinds on panic (so panics can be caught), 0 for `panic = "abort"`.
    pub panic_unwind: u32,
    /// Version of the SDK the library was built with.
    pub sdk_version: FfStr,
}

// SAFETY: the header is immutable and points only at 'static string data.
unsafe impl Sync for PluginHeader {}

impl PluginHeader {
    /// The header of a library built now; `panic_unwind` is
    /// `cfg!(panic = "unwind")` as seen by the plugin crate.
    pub const fn new(panic_unwind: bool) -> PluginHeader {
        PluginHeader {
            magic: MAGIC,
            abi_version: ABI_VERSION,
            panic_unwind: panic_unwind as u32,
            sdk_version: FfStr::new(SDK_VERSION),
        }
    }
}

/// What the engine hands a plugin when it loads it.
#[repr(C)]
pub struct FfHost {
    /// The engine's [`ABI_VERSION`].
    pub abi_version: u32,
    /// The most verbose [`log_level`] the host currently records.
    pub max_log_level: extern "C" fn() -> u32,
    /// Logs one event: [`log_level`], target (module path), message with fields.
    pub log: extern "C" fn(level: u32, target: FfStr, message: FfStr),
}

/// Where a plugin reports why a call failed (host-owned; call `set` at most once).
#[repr(C)]
pub struct FfErrorSink {
    /// Host state.
    pub ctx: *mut c_void,
    /// `kind` from [`error_kind`]; `detail` as that kind says.
    pub set: unsafe extern "C" fn(ctx: *mut c_void, kind: u32, detail: FfStr, message: FfStr),
}

/// Where a plugin publishes outputs (host-owned). The host copies the value
/// before returning; returns [`STATUS_OK`] or [`STATUS_ERROR`] (bad port or value).
#[repr(C)]
pub struct FfEmitter {
    /// Host state.
    pub ctx: *mut c_void,
    /// Publishes `value` on output number `port`.
    pub emit: unsafe extern "C" fn(ctx: *mut c_void, port: u32, value: *const FfStream) -> u32,
}

/// What a node is told when it is built (see `BuildContext`).
#[repr(C)]
pub struct FfBuildContext {
    /// Node id.
    pub node_id: FfStr,
    /// Engine step, s.
    pub dt: f64,
    /// Steps the run will take.
    pub steps: u64,
    /// The graph's seed.
    pub seed: u64,
    /// Output directory (empty: none).
    pub out_dir: FfStr,
    /// Directory of the graph file.
    pub graph_dir: FfStr,
}

/// The values on one input port.
#[repr(C)]
pub struct FfInput {
    /// Values (several for a multi-input), each valid during the call.
    pub values: FfSlice<FfStream>,
}

/// What a node sees in one step (see `ProcessContext`).
#[repr(C)]
pub struct FfProcessContext {
    /// Step index.
    pub step: u64,
    /// Simulation time, s.
    pub time: f64,
    /// Engine step, s.
    pub dt: f64,
    /// Simulated time since the node last ran, s.
    pub elapsed: f64,
    /// One entry per declared input port, in declaration order.
    pub inputs: FfSlice<FfInput>,
    /// Output directory (empty: none).
    pub out_dir: FfStr,
    /// Where outputs go.
    pub emitter: FfEmitter,
}

/// What a node is told when the run ends (see `FinishContext`).
#[repr(C)]
pub struct FfFinishContext {
    /// Steps that ran.
    pub steps: u64,
    /// Simulation time at the end, s.
    pub time: f64,
    /// Output directory (empty: none).
    pub out_dir: FfStr,
}

/// The table a plugin's entry point returns; it lives as long as the library.
#[repr(C)]
pub struct FfPlugin {
    /// [`ABI_VERSION`] again, as the table's layout version.
    pub abi_version: u32,
    /// Plugin (crate) name.
    pub name: FfStr,
    /// Plugin version.
    pub version: FfStr,
    /// JSON array of the node types' declarations (`NodeTypeInfo`).
    pub node_types_json: FfStr,
    /// Builds node type number `type_index` from its validated parameters
    /// (JSON, the graph's parameter syntax); writes the node to `*node`.
    pub create: unsafe extern "C" fn(
        type_index: u32,
        params_json: FfStr,
        ctx: *const FfBuildContext,
        node: *mut *mut c_void,
        err: FfErrorSink,
    ) -> u32,
    /// Emits the value `@prev` consumers of output `port` see at step 0, if any.
    pub initial:
        unsafe extern "C" fn(node: *mut c_void, port: u32, out: FfEmitter, err: FfErrorSink) -> u32,
    /// Runs one step.
    pub process: unsafe extern "C" fn(
        node: *mut c_void,
        ctx: *const FfProcessContext,
        err: FfErrorSink,
    ) -> u32,
    /// Called once after the last step.
    pub finish: unsafe extern "C" fn(
        node: *mut c_void,
        ctx: *const FfFinishContext,
        err: FfErrorSink,
    ) -> u32,
    /// Drops the node.
    pub destroy: unsafe extern "C" fn(node: *mut c_void),
}

// SAFETY: the table is immutable; its strings point at data that lives as
// long as the library, and its functions are callable from any thread.
unsafe impl Sync for FfPlugin {}
unsafe impl Send for FfPlugin {}

#[cfg(test)]
mod tests {
    use super::*;

    fn roundtrip(s: Stream) {
        let view = StreamView::new(&s);
        // SAFETY: the view borrows `s`, alive here.
        let back = unsafe { view.raw().read() }.unwrap().to_stream();
        assert_eq!(back, s);
    }

    #[test]
    fn every_stream_type_survives_a_view_and_copy() {
        let v = |x: f32| Vec3::new(x, 2.0 * x, -x);
        roundtrip(Stream::Particles(Particles {
            positions: vec![v(1.0), v(2.0)],
            velocities: vec![v(0.5), v(0.25)],
            densities: vec![1000.0, 1001.0],
            pressures: vec![],
            spacing: 0.001,
            mass: 1e-6,
        }));
        roundtrip(Stream::ScalarField(ScalarField {
            name: "density".into(),
            positions: vec![v(1.0)],
            values: vec![3.0],
        }));
        roundtrip(Stream::VectorField(VectorField {
            name: "h0".into(),
            positions: vec![v(1.0), v(3.0)],
            values: vec![v(7.0), v(8.0)],
        }));
        roundtrip(Stream::Magnets(Magnets {
            sources: vec![FieldSource {
                kind: SourceKind::Coil,
                label: "coil/0".into(),
                position: v(1.0),
                moment: v(2.0),
                field: Vec3::ZERO,
                length: 0.02,
                radius: 0.01,
            }],
        }));
        roundtrip(Stream::Mesh(Mesh {
            vertices: vec![v(0.0), v(1.0), v(2.0)],
            normals: vec![],
            triangles: vec![[0, 1, 2]],
        }));
        roundtrip(Stream::Image(Image {
            width: 2,
            height: 1,
            rgb: vec![1, 2, 3, 4, 5, 6],
        }));
        let mut m = Metrics::default();
        m.push("a", 1.5);
        m.push("b", -2.0);
        roundtrip(Stream::Metrics(m));
    }

    #[test]
    fn inconsistent_views_are_refused_with_the_array_named() {
        let pos = [Vec3::ZERO, Vec3::X];
        let vals = [Vec3::ONE];
        let raw = FfStream {
            kind: stream_type_code(StreamType::VectorField),
            data: FfStreamData {
                vector_field: FfVectorField {
                    name: FfStr::new("h0"),
                    positions: vecs(&pos),
                    values: vecs(&vals),
                },
            },
        };
        // SAFETY: the arrays live in this frame.
        let e = unsafe { raw.read() }.unwrap_err();
        assert!(e.contains("`values` has 1 entries for 2 positions"), "{e}");
        let bad = FfStream { kind: 99, ..raw };
        // SAFETY: as above.
        assert!(
            unsafe { bad.read() }
                .unwrap_err()
                .contains("unknown stream kind")
        );
    }
}
