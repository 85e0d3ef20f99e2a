//! Pictures of the fluid (§5 of the paper): the `render` node, a CPU ray
//! tracer producing an `image` stream and PNG frames, a contact sheet and
//! an animated preview at the end of the run; the `povray` node, which
//! writes the scene for POV-Ray as the paper rendered it; and `mesh_shape`,
//! formula meshes for checks and demos.
//!
//! The paper neglects light scattering inside the fluid because the albedo
//! of a black colloid is tiny; so does this renderer. The fluid shows
//! only its Fresnel reflection of a studio and of the key light.

pub mod bvh;
pub mod camera;
pub mod material;
pub mod povray;
pub mod scene;
pub mod shapes;
pub mod sheet;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use ferroflow_engine::prelude::*;
use glam::Vec3;

use camera::Camera;
use material::Look;
use scene::{Dish, Light, Scene, SceneSettings};

/// Frames at most in the GIF preview (evenly spaced over the run).
const MAX_PREVIEW_FRAMES: usize = 120;

/// The parameters shared by `render` and `povray`: picture, camera, light,
/// dish and floor.
fn view_params() -> Vec<ParamSpec> {
    vec![
        ParamSpec::int("width", "px", 640, "picture width")
            .min(1.0)
            .max(16384.0)
            .constant(),
        ParamSpec::int("height", "px", 480, "picture height")
            .min(1.0)
            .max(16384.0)
            .constant(),
        ParamSpec::vec3(
            "camera_position",
            "m",
            [0.075, -0.105, 0.075],
            "eye position",
        ),
        ParamSpec::vec3(
            "camera_target",
            "m",
            [0.0, 0.0, 0.004],
            "point the camera looks at",
        ),
        ParamSpec::float("fov", "rad", 0.6, "vertical field of view")
            .positive()
            .max(3.0),
        ParamSpec::vec3(
            "light_position",
            "m",
            [-0.16, -0.12, 0.3],
            "centre of the spherical key light",
        ),
        ParamSpec::float(
            "light_radius",
            "m",
            0.04,
            "radius of the key light (larger: softer shadows)",
        )
        .positive(),
        ParamSpec::float(
            "light_radiance",
            "",
            40.0,
            "key light radiance, relative to the studio's walls (about 0.1–0.3)",
        )
        .min(0.0),
        ParamSpec::bool(
            "dish",
            true,
            "draw the dish (an open cylinder holding the fluid)",
        ),
        ParamSpec::vec3(
            "dish_center",
            "m",
            [0.0, 0.0, 0.0],
            "centre of the dish's inner bottom",
        )
        .constant(),
        ParamSpec::float("dish_radius", "m", 0.05, "inner radius of the dish")
            .positive()
            .constant(),
        ParamSpec::float(
            "dish_height",
            "m",
            0.015,
            "wall height above the inner bottom",
        )
        .positive()
        .constant(),
        ParamSpec::float("dish_wall", "m", 0.002, "wall and bottom thickness")
            .positive()
            .constant(),
        ParamSpec::bool("floor", true, "draw a floor plane"),
        ParamSpec::float(
            "floor_z",
            "m",
            -0.08,
            "floor height (below the magnets so they show)",
        )
        .constant(),
        ParamSpec::float(
            "magnet_radius",
            "m",
            0.01,
            "drawn radius of a magnet whose source gives none",
        )
        .positive()
        .constant(),
        ParamSpec::float(
            "magnet_length",
            "m",
            0.02,
            "drawn length of a magnet whose source gives none",
        )
        .positive()
        .constant(),
    ]
}

/// The view at time `t`, checked.
#[derive(Clone, Copy, Debug)]
pub(crate) struct View {
    pub(crate) camera: Camera,
    pub(crate) fov: f32,
    pub(crate) target: Vec3,
    pub(crate) light: Light,
    pub(crate) dish: Option<Dish>,
    pub(crate) floor_z: Option<f32>,
    pub(crate) magnet_size: (f32, f32),
}

impl View {
    pub(crate) fn at(p: &ParamSet, t: f64) -> Result<View, NodeError> {
        let (w, h) = (p.int("width") as u32, p.int("height") as u32);
        let pos = p.vec3_at("camera_position", t).as_vec3();
        let target = p.vec3_at("camera_target", t).as_vec3();
        let fov = p.f64_at("fov", t) as f32;
        let camera = Camera::look_at(pos, target, Vec3::Z, fov, w, h)
            .map_err(|e| NodeError::param("camera_position", format!("{e} at t = {t} s")))?;
        let dish = p.bool("dish").then(|| Dish {
            center: p.vec3("dish_center").as_vec3(),
            radius: p.f64("dish_radius") as f32,
            height: p.f64("dish_height") as f32,
            wall: p.f64("dish_wall") as f32,
        });
        Ok(View {
            camera,
            fov,
            target,
            light: Light {
                position: p.vec3_at("light_position", t).as_vec3(),
                radius: p.f64_at("light_radius", t) as f32,
                radiance: p.f64_at("light_radiance", t) as f32,
            },
            dish,
            floor_z: p.bool("floor").then(|| p.f64("floor_z") as f32),
            magnet_size: (p.f64("magnet_radius") as f32, p.f64("magnet_length") as f32),
        })
    }
}

/// A relative path parameter below the run's output directory.
fn relative_path(
    p: &ParamSet,
    name: &str,
    may_be_empty: bool,
) -> Result<Option<PathBuf>, NodeError> {
    let s = p.str(name);
    if s.is_empty() {
        return if may_be_empty {
            Ok(None)
        } else {
            Err(NodeError::param(
                name,
                format!(
                    "parameter `{name}` is empty: it must name a directory below the run's output directory (e.g. `frames`)"
                ),
            ))
        };
    }
    let path = PathBuf::from(s);
    if path.is_absolute()
        || path
            .components()
            .any(|c| matches!(c, std::path::Component::ParentDir))
    {
        return Err(NodeError::param(
            name,
            format!(
                "parameter `{name}` is `{}`: it must be a relative path inside the run's output directory (no `..`)",
                ferroflow_engine::spec::esc(s)
            ),
        ));
    }
    Ok(Some(path))
}

/// Creates the folders above `path` (`contact_sheet: sub/dir/sheet.png`),
/// as `--out` itself is created.
fn create_parent(path: &Path) -> Result<(), String> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => std::fs::create_dir_all(dir)
            .map_err(|e| format!("cannot create directory {}: {e}", dir.display())),
        _ => Ok(()),
    }
}

/// Most pixels of one picture (8192 × 8192): the frame buffers are
/// allocated at the first step, a few bytes per pixel and sample.
pub const MAX_PIXELS: i64 = 1 << 26;

/// Refuses a picture of more than [`MAX_PIXELS`].
pub(crate) fn check_pixels(p: &ParamSet) -> Result<(), NodeError> {
    let (w, h) = (p.int("width"), p.int("height"));
    if w.saturating_mul(h) > MAX_PIXELS {
        return Err(NodeError::param(
            "width",
            format!(
                "`width` × `height` = {w} × {h} = {} pixels; a picture may have at most {} (8192 × 8192)",
                ferroflow_engine::spec::fmt_count((w as f64) * (h as f64)),
                ferroflow_engine::spec::fmt_count(MAX_PIXELS as f64)
            ),
        ));
    }
    Ok(())
}

struct RenderNode {
    samples: u32,
    look: Look,
    dir: PathBuf,
    sheet: Option<PathBuf>,
    preview: Option<PathBuf>,
    sheet_frames: usize,
    sheet_columns: u32,
    preview_width: u32,
    preview_fps: f64,
    /// Simulation time and file of each frame written.
    frames: Vec<(f64, PathBuf)>,
}

impl RenderNode {
    fn settings(&self, view: &View) -> SceneSettings {
        SceneSettings {
            camera: view.camera,
            light: view.light,
            dish: view.dish,
            floor_z: view.floor_z,
            magnet_size: view.magnet_size,
            look: self.look,
            samples: self.samples,
        }
    }

    fn write_summaries(&self, out: &Path) -> Result<(), String> {
        if self.frames.is_empty() {
            return Ok(());
        }
        if let Some(name) = &self.sheet {
            let picks = sheet::evenly_spaced(self.frames.len(), self.sheet_frames);
            let mut thumbs = Vec::with_capacity(picks.len());
            for &k in &picks {
                let (t, path) = &self.frames[k];
                thumbs.push((
                    *t,
                    sheet::downscale(&sheet::read_png(path)?, self.preview_width),
                ));
            }
            let path = out.join(name);
            create_parent(&path)?;
            sheet::write_png(&path, &sheet::contact_sheet(&thumbs, self.sheet_columns))?;
            tracing::info!(
                "contact sheet of {} frames: {}",
                thumbs.len(),
                path.display()
            );
        }
        if let Some(name) = &self.preview {
            let picks = sheet::evenly_spaced(self.frames.len(), MAX_PREVIEW_FRAMES);
            let mut imgs = Vec::with_capacity(picks.len());
            for &k in &picks {
                imgs.push(sheet::downscale(
                    &sheet::read_png(&self.frames[k].1)?,
                    self.preview_width,
                ));
            }
            // Keep the playback speed when frames were skipped.
            let stride = self.frames.len() as f64 / picks.len() as f64;
            let delay = (100.0 * stride / self.preview_fps)
                .round()
                .clamp(2.0, 65535.0) as u16;
            let path = out.join(name);
            create_parent(&path)?;
            sheet::write_gif(&path, &imgs, delay)?;
            tracing::info!("animated preview: {}", path.display());
            if let Some(ffmpeg) = sheet::on_path("ffmpeg") {
                let mp4 = path.with_extension("mp4");
                // A missing codec in the local ffmpeg must not fail the run: the GIF is there.
                match sheet::write_mp4(&ffmpeg, &out.join(&self.dir), self.preview_fps, &mp4) {
                    Ok(()) => tracing::info!("video: {}", mp4.display()),
                    Err(e) => tracing::warn!("no MP4 preview: {e}"),
                }
            }
        }
        Ok(())
    }
}

impl Node for RenderNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let view = View::at(ctx.params(), ctx.time)?;
        let scene = Scene::new(
            ctx.mesh("mesh"),
            ctx.magnets("magnets"),
            self.settings(&view),
        )
        .map_err(|message| NodeError::Input {
            port: "mesh".into(),
            message,
        })?;
        let frame = scene.render();
        if let Some(out) = ctx.out_dir() {
            let dir = out.join(&self.dir);
            std::fs::create_dir_all(&dir).map_err(|e| {
                NodeError::io(
                    format!("cannot create frame directory {}", dir.display()),
                    e,
                )
            })?;
            let path = dir.join(format!("frame_{:04}.png", self.frames.len() + 1));
            sheet::write_png(&path, &frame.image).map_err(NodeError::Failed)?;
            self.frames.push((ctx.time, path));
        }
        ctx.emit("image", frame.image);
        Ok(())
    }

    fn finish(&mut self, ctx: &FinishContext<'_>) -> Result<(), NodeError> {
        match ctx.out_dir {
            Some(out) => self.write_summaries(out).map_err(NodeError::Failed),
            None => Ok(()),
        }
    }
}

fn render_info() -> NodeTypeInfo {
    let mut info = NodeTypeInfo::new(
        "render",
        "Ray-traces the fluid mesh as glossy black ferrofluid (Fresnel reflection of a studio, no scattering, paper §5) in a dish above a floor, with the magnets and a soft key light; emits the picture and writes DIR/frames/frame_0001.png, ...; at the end of the run a contact sheet and an animated GIF (and MP4 when ffmpeg is on the PATH).",
    )
    .input(PortSpec::new("mesh", StreamType::Mesh, "the fluid surface").unit("m"))
    .input(PortSpec::optional("magnets", StreamType::Magnets, "field sources, drawn as cylinders (north face red)"))
    .output(PortSpec::new("image", StreamType::Image, "the rendered frame (sRGB)"));
    info.params.extend(view_params());
    info.params.extend([
        ParamSpec::int("samples", "", 4, "camera rays per pixel (antialiasing, soft shadows, glossy reflection)").min(1.0).max(4096.0).constant(),
        ParamSpec::float("fluid_ior", "", 1.5, "refractive index of the fluid (sets its reflectance, 4% head-on at 1.5)").greater_than(1.0).constant(),
        ParamSpec::float("fluid_roughness", "", 0.02, "spread of the fluid's reflections (0: mirror)").min(0.0).max(1.0).constant(),
        ParamSpec::float("exposure", "", 1.0, "brightness multiplier before tone mapping").positive().constant(),
        ParamSpec::string("dir", "frames", "directory of the PNG frames, below the run's output directory"),
        ParamSpec::string("contact_sheet", "contact_sheet.png", "contact sheet file below the output directory (empty: none)"),
        ParamSpec::string("preview", "preview.gif", "animated GIF preview below the output directory (empty: none); an MP4 beside it when ffmpeg is found"),
        ParamSpec::int("sheet_frames", "", 12, "frames on the contact sheet, evenly spaced over the run").min(1.0).max(400.0).constant(),
        ParamSpec::int("sheet_columns", "", 4, "columns of the contact sheet").min(1.0).max(40.0).constant(),
        ParamSpec::int("preview_width", "px", 320, "width of contact-sheet thumbnails and preview frames").min(16.0).max(4096.0).constant(),
        ParamSpec::float("preview_fps", "Hz", 15.0, "playback rate of the preview").positive().max(100.0).constant(),
    ]);
    info
}

fn build_render(p: &ParamSet) -> Result<RenderNode, NodeError> {
    // Refuse a degenerate camera or an oversized picture before the first step.
    View::at(p, 0.0)?;
    check_pixels(p)?;
    Ok(RenderNode {
        samples: p.int("samples") as u32,
        look: Look {
            fluid_ior: p.f64("fluid_ior") as f32,
            fluid_roughness: p.f64("fluid_roughness") as f32,
            exposure: p.f64("exposure") as f32,
        },
        dir: relative_path(p, "dir", false)?.unwrap_or_default(),
        sheet: relative_path(p, "contact_sheet", true)?,
        preview: relative_path(p, "preview", true)?,
        sheet_frames: p.int("sheet_frames") as usize,
        sheet_columns: p.int("sheet_columns") as u32,
        preview_width: p.int("preview_width") as u32,
        preview_fps: p.f64("preview_fps"),
        frames: Vec::new(),
    })
}

/// Registers `render`, `povray` and `mesh_shape`.
pub fn register(r: &mut Registry) {
    r.register_fn(render_info(), |p, _ctx| Ok(Box::new(build_render(p)?)));
    povray::register(r);
    shapes::register(r);
}

/// Renders one frame of `mesh` (and `magnets`) at time 0 as a `render`
/// node with parameters `params` (YAML mapping; defaults for the rest)
/// would: for benchmarks and checks.
pub fn render_once(
    params: &str,
    mesh: Option<&Mesh>,
    magnets: Option<&Magnets>,
) -> Result<scene::Frame, String> {
    let p = parse_params(&render_info().params, params)?;
    let node = build_render(&p).map_err(|e| e.to_string())?;
    let view = View::at(&p, 0.0).map_err(|e| e.to_string())?;
    Ok(Scene::new(mesh, magnets, node.settings(&view))?.render())
}

/// The view parameters from YAML `given`, defaults filled in.
#[cfg(test)]
fn default_params(given: &str) -> Result<ParamSet, String> {
    parse_params(&view_params(), given)
}

/// Parameters `specs` from a YAML mapping `given`, defaults filled in.
fn parse_params(specs: &[ParamSpec], given: &str) -> Result<ParamSet, String> {
    let value: serde_yaml::Value = serde_yaml::from_str(given).map_err(|e| e.to_string())?;
    ferroflow_engine::params::validate_params(specs, &value).map_err(|errs| {
        errs.iter()
            .map(|e| format!("{}: {}", e.path, e.message))
            .collect::<Vec<_>>()
            .join("; ")
    })
}
