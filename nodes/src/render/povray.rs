//! `povray`: one POV-Ray scene per frame, as the paper rendered (§5): the
//! fluid as a `mesh2` with vertex normals and a black glossy Fresnel
//! finish, the camera, an area key light, studio panels seen only in
//! reflections, the dish, the floor and the magnets. With `render` set it
//! also runs `povray` on each scene.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;

use ferroflow_engine::prelude::*;
use glam::Vec3;

use super::shapes::unit_normals;
use super::{View, relative_path, sheet, view_params};

/// A POV-Ray vector in our (right-handed, z-up) coordinates.
fn v(p: Vec3) -> String {
    format!("<{}, {}, {}>", p.x, p.y, p.z)
}

/// The scene file text for one frame.
pub(crate) fn scene_text(
    mesh: Option<&Mesh>,
    magnets: Option<&Magnets>,
    view: &View,
    ior: f64,
) -> Result<String, String> {
    let (w, h) = view.camera.size();
    let aspect = w as f32 / h as f32;
    // POV-Ray's `angle` is horizontal.
    let hfov = 2.0 * ((0.5 * view.fov).tan() * aspect).atan();
    let mut s = String::new();
    let _ = writeln!(
        s,
        "// ferroflow frame scene: z up, metres. Render: povray +W{w} +H{h} +A0.1 +FN scene.pov"
    );
    s.push_str("#version 3.7;\nglobal_settings { assumed_gamma 1.0 max_trace_level 8 }\n\n");
    // `right -x` with `sky z` keeps our right-handed axes.
    let _ = writeln!(
        s,
        "camera {{\n  location {}\n  sky <0, 0, 1>\n  up <0, 0, 1>\n  right <{}, 0, 0>\n  angle {}\n  look_at {}\n}}\n",
        v(view.camera.position),
        -aspect,
        hfov.to_degrees(),
        v(view.target)
    );
    let l = &view.light;
    let d = 2.0 * l.radius;
    let _ = writeln!(
        s,
        "light_source {{\n  {}\n  color rgb 1.2\n  area_light <{d}, 0, 0>, <0, {d}, 0>, 6, 6\n  adaptive 1 jitter circular orient\n}}\n",
        v(l.position)
    );
    // The studio: grey cyclorama, an overhead soft box and two strip lights,
    // visible only in reflections (`no_image`), as in the built-in renderer.
    s.push_str(
        "sky_sphere { pigment { gradient z color_map { [0.0 rgb 0.05] [0.5 rgb 0.10] [1.0 rgb 0.32] } scale 2 translate -1 } }\n\
         #declare Panel = finish { emission 2.5 diffuse 0 specular 0 }\n\
         box { <-0.25, -0.25, 0>, <0.25, 0.25, 0.001> pigment { rgb 1 } finish { Panel } no_shadow no_image\n  rotate <-12, 14, 0> translate <-0.25, -0.2, 1> }\n\
         box { <-0.03, 0, 0>, <0.03, 0.001, 0.6> pigment { rgb 0.8 } finish { Panel } no_shadow no_image\n  translate <-0.9, 0, 0.05> rotate <0, 0, -20> }\n\
         box { <-0.03, 0, 0>, <0.03, 0.001, 0.6> pigment { rgb 0.5 } finish { Panel } no_shadow no_image\n  translate <0.9, 0, 0.05> rotate <0, 0, 20> }\n\n",
    );
    if let Some(fz) = view.floor_z {
        let _ = writeln!(
            s,
            "plane {{ <0, 0, 1>, {fz} pigment {{ rgb 0.5 }} finish {{ diffuse 0.8 ambient 0.05 }} }}\n"
        );
    }
    if let Some(dish) = &view.dish {
        let c = dish.center;
        let z = Vec3::Z;
        let _ = writeln!(
            s,
            "difference {{\n  cylinder {{ {}, {}, {} }}\n  cylinder {{ {}, {}, {} }}\n  pigment {{ rgb <0.78, 0.78, 0.8> }}\n  finish {{ diffuse 0.8 ambient 0.05 specular 0.3 roughness 0.01 reflection {{ 0.0, 1.0 fresnel on }} }}\n  interior {{ ior 1.5 }}\n}}\n",
            v(c - z * dish.wall),
            v(c + z * dish.height),
            dish.radius + dish.wall,
            v(c),
            v(c + z * (dish.height + dish.wall)),
            dish.radius
        );
    }
    for src in magnets.map(|m| m.sources.as_slice()).unwrap_or_default() {
        // Uniform fields and coils are apparatus around the scene: not drawn.
        if src.kind != SourceKind::Dipole {
            continue;
        }
        let r = if src.radius > 0.0 {
            src.radius
        } else {
            view.magnet_size.0
        };
        let half = 0.5
            * if src.length > 0.0 {
                src.length
            } else {
                view.magnet_size.1
            };
        let a = src.axis();
        let (lo, hi) = (src.position - a * half, src.position + a * half);
        let _ = writeln!(
            s,
            "// {}\ncylinder {{ {}, {}, {r} pigment {{ rgb 0.57 }} finish {{ metallic reflection 0.5 specular 0.4 roughness 0.05 }} }}\ncylinder {{ {}, {}, {} pigment {{ rgb <0.55, 0.05, 0.04> }} }}\n",
            src.label,
            v(lo),
            v(hi),
            v(hi - a * (0.02 * half)),
            v(hi + a * (0.002 * half)),
            r * 1.001
        );
    }
    if let Some(mesh) = mesh.filter(|m| !m.triangles.is_empty()) {
        write_mesh2(&mut s, mesh, ior)?;
    }
    Ok(s)
}

/// The fluid as a `mesh2` with vertex normals and the black glossy finish.
fn write_mesh2(s: &mut String, mesh: &Mesh, ior: f64) -> Result<(), String> {
    let normals = unit_normals(mesh)?;
    let n = mesh.vertices.len();
    s.reserve(n * 80 + mesh.triangles.len() * 24);
    let _ = writeln!(
        s,
        "// ferrofluid surface: {n} vertices, {} triangles\nmesh2 {{\n  vertex_vectors {{ {n},",
        mesh.triangles.len()
    );
    for p in &mesh.vertices {
        let _ = writeln!(s, "    {},", v(*p));
    }
    let _ = writeln!(s, "  }}\n  normal_vectors {{ {n},");
    for p in &normals {
        let _ = writeln!(s, "    {},", v(*p));
    }
    let _ = writeln!(s, "  }}\n  face_indices {{ {},", mesh.triangles.len());
    for t in &mesh.triangles {
        let _ = writeln!(s, "    <{}, {}, {}>,", t[0], t[1], t[2]);
    }
    // Black: the colloid absorbs what it does not reflect (no scattering, §5).
    let _ = writeln!(
        s,
        "  }}\n  material {{\n    texture {{\n      pigment {{ rgb <0.012, 0.010, 0.009> }}\n      finish {{ ambient 0 diffuse 0.05 specular 0.8 roughness 0.002 reflection {{ 0.0, 1.0 fresnel on }} conserve_energy }}\n    }}\n    interior {{ ior {ior} }}\n  }}\n}}"
    );
    Ok(())
}

/// Runs POV-Ray on `pov`, writing a PNG of `width` × `height` beside it.
pub fn run_povray(povray: &Path, pov: &Path, width: u32, height: u32) -> Result<PathBuf, String> {
    let dir = pov.parent().unwrap_or(Path::new("."));
    let name = pov
        .file_name()
        .ok_or_else(|| format!("{} is not a file", pov.display()))?;
    let png = pov.with_extension("png");
    // Relative names in the scene's directory: POV-Ray's I/O restrictions allow it.
    let o = Command::new(povray)
        .current_dir(dir)
        .arg(format!("+I{}", Path::new(name).display()))
        .arg(format!(
            "+O{}",
            Path::new(png.file_name().unwrap_or_default()).display()
        ))
        .args([format!("+W{width}"), format!("+H{height}")])
        .args(["+FN", "-D", "+A0.1", "-V", "-GA"])
        .output()
        .map_err(|e| format!("cannot start {}: {e}", povray.display()))?;
    if !o.status.success() || !png.is_file() {
        let err = String::from_utf8_lossy(&o.stderr);
        let tail: Vec<&str> = err.lines().rev().take(8).collect();
        return Err(format!(
            "povray failed on {} ({}): {}",
            pov.display(),
            o.status,
            tail.into_iter().rev().collect::<Vec<_>>().join("\n")
        ));
    }
    Ok(png)
}

struct PovrayNode {
    dir: PathBuf,
    ior: f64,
    povray: Option<PathBuf>,
    frames: usize,
}

impl Node for PovrayNode {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let Some(out) = ctx.out_dir() else {
            return Ok(());
        };
        let view = View::at(ctx.params(), ctx.time)?;
        let text = scene_text(ctx.mesh("mesh"), ctx.magnets("magnets"), &view, self.ior).map_err(
            |message| NodeError::Input {
                port: "mesh".into(),
                message,
            },
        )?;
        let dir = out.join(&self.dir);
        std::fs::create_dir_all(&dir).map_err(|e| {
            NodeError::io(
                format!("cannot create scene directory {}", dir.display()),
                e,
            )
        })?;
        self.frames += 1;
        let pov = dir.join(format!("frame_{:04}.pov", self.frames));
        std::fs::write(&pov, text)
            .map_err(|e| NodeError::io(format!("cannot write {}", pov.display()), e))?;
        if let Some(povray) = &self.povray {
            let (w, h) = view.camera.size();
            run_povray(povray, &pov, w, h).map_err(NodeError::Failed)?;
        }
        Ok(())
    }
}

/// Registers `povray`.
pub fn register(r: &mut Registry) {
    let mut info = NodeTypeInfo::new(
        "povray",
        "Writes one POV-Ray scene per frame (DIR/povray/frame_0001.pov, ...): the fluid as mesh2 with normals and a black glossy Fresnel finish, camera, area light, dish, floor and magnets, as the paper rendered (§5); optionally renders each with povray.",
    )
    .input(PortSpec::new("mesh", StreamType::Mesh, "the fluid surface").unit("m"))
    .input(PortSpec::optional("magnets", StreamType::Magnets, "field sources, drawn as cylinders"));
    info.params.extend(view_params());
    info.params.extend([
        ParamSpec::float("fluid_ior", "", 1.5, "refractive index of the fluid (Fresnel reflectance)").greater_than(1.0).constant(),
        ParamSpec::string("dir", "povray", "directory of the scenes, below the run's output directory"),
        ParamSpec::choice("render", &["never", "if_available", "always"], "never", "run povray on each scene: never, when it is on the PATH, or always (an error when it is missing)").constant(),
    ]);
    r.register_fn(info, |p, _ctx| {
        View::at(p, 0.0)?;
        super::check_pixels(p)?;
        let povray = match p.str("render") {
            "never" => None,
            mode => match sheet::on_path("povray") {
                Some(exe) => Some(exe),
                None if mode == "always" => {
                    return Err(NodeError::param(
                        "render",
                        "`always` needs povray on the PATH, and it is not there (Debian: apt-get install povray); use `if_available` to write scenes only",
                    ));
                }
                None => {
                    tracing::info!("povray is not on the PATH: writing scenes without rendering them");
                    None
                }
            },
        };
        Ok(Box::new(PovrayNode {
            dir: relative_path(p, "dir", false)?.unwrap_or_default(),
            ior: p.f64("fluid_ior"),
            povray,
            frames: 0,
        }))
    });
}

#[cfg(test)]
mod tests {
    use super::super::shapes::uv_sphere;
    use super::*;

    #[test]
    fn scene_holds_the_mesh_with_normals_camera_and_light() {
        let p = super::super::default_params("{width: 320, height: 240}").unwrap();
        let view = View::at(&p, 0.0).unwrap();
        let mesh = uv_sphere(Vec3::new(0.0, 0.0, 0.01), 0.01, 16, 8);
        let text = scene_text(Some(&mesh), None, &view, 1.5).unwrap();
        let nv = mesh.vertices.len();
        assert!(text.contains(&format!("vertex_vectors {{ {nv},")));
        assert!(text.contains(&format!("normal_vectors {{ {nv},")));
        assert!(text.contains(&format!("face_indices {{ {},", mesh.triangles.len())));
        assert!(text.contains("fresnel on") && text.contains("ior 1.5"));
        assert!(
            text.contains("camera {")
                && text.contains("light_source {")
                && text.contains("area_light")
        );
        assert_eq!(text.matches("{").count(), text.matches("}").count());
        // An empty mesh leaves the mesh2 out (POV-Ray refuses an empty one).
        let empty = scene_text(Some(&Mesh::default()), None, &view, 1.5).unwrap();
        assert!(!empty.contains("mesh2"));
    }

    #[test]
    fn bad_triangle_indices_are_reported() {
        let p = super::super::default_params("{}").unwrap();
        let view = View::at(&p, 0.0).unwrap();
        let mesh = Mesh {
            vertices: vec![Vec3::ZERO; 2],
            normals: vec![],
            triangles: vec![[0, 1, 2]],
        };
        let e = scene_text(Some(&mesh), None, &view, 1.5).unwrap_err();
        assert!(e.contains("triangle 0"), "{e}");
    }

    #[test]
    fn scene_with_magnets_and_dish_renders_with_povray_when_installed() {
        let Some(povray) = sheet::on_path("povray") else {
            eprintln!(
                "povray is not on the PATH: this scene was NOT rendered (tests/render.rs installs it)"
            );
            return;
        };
        let p = super::super::default_params("{width: 64, height: 48}").unwrap();
        let view = View::at(&p, 0.0).unwrap();
        let magnets = Magnets {
            sources: vec![FieldSource {
                kind: SourceKind::Dipole,
                label: "magnet/0".into(),
                position: Vec3::new(0.0, 0.0, -0.03),
                moment: Vec3::new(0.0, 0.0, 3.0),
                field: Vec3::ZERO,
                length: 0.0,
                radius: 0.0,
            }],
        };
        let mut mesh = uv_sphere(Vec3::new(0.0, 0.0, 0.01), 0.01, 16, 8);
        mesh.normals.clear();
        let text = scene_text(Some(&mesh), Some(&magnets), &view, 1.5).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let pov = dir.path().join("scene.pov");
        std::fs::write(&pov, text).unwrap();
        let png = run_povray(&povray, &pov, 64, 48).unwrap();
        let img = sheet::read_png(&png).unwrap();
        assert_eq!((img.width, img.height), (64, 48));
    }
}
