//! `export_mesh`: writes every mesh it receives as one file of a numbered
//! sequence, `OUT/<folder>/frame_0001.ply`, `frame_0002.ply`, ..., which
//! Blender, Houdini and ParaView import as an animation (binary PLY, or
//! Wavefront OBJ with normals).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use ferroflow_engine::prelude::*;

/// File format of the sequence.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    /// Binary little-endian PLY: float x y z nx ny nz per vertex, uchar/uint face lists.
    Ply,
    /// Wavefront OBJ: `v`, `vn`, `f a//a b//b c//c` (1-based).
    Obj,
}

impl MeshFormat {
    /// File extension, without the dot.
    pub fn extension(self) -> &'static str {
        match self {
            MeshFormat::Ply => "ply",
            MeshFormat::Obj => "obj",
        }
    }
}

/// Writes `mesh` to `path` in `format`. `comment` goes into the file's header.
pub fn write_mesh(
    path: &Path,
    mesh: &Mesh,
    format: MeshFormat,
    comment: &str,
) -> std::io::Result<()> {
    let mut w = BufWriter::new(File::create(path)?);
    let has_normals = mesh.normals.len() == mesh.vertices.len() && !mesh.vertices.is_empty();
    match format {
        MeshFormat::Ply => {
            write!(
                w,
                "ply\nformat binary_little_endian 1.0\ncomment {comment}\nelement vertex {}\n\
                 property float x\nproperty float y\nproperty float z\n",
                mesh.vertices.len()
            )?;
            if has_normals {
                w.write_all(b"property float nx\nproperty float ny\nproperty float nz\n")?;
            }
            write!(
                w,
                "element face {}\nproperty list uchar uint vertex_indices\nend_header\n",
                mesh.triangles.len()
            )?;
            for (i, v) in mesh.vertices.iter().enumerate() {
                for c in v.to_array() {
                    w.write_all(&c.to_le_bytes())?;
                }
                if has_normals {
                    for c in mesh.normals[i].to_array() {
                        w.write_all(&c.to_le_bytes())?;
                    }
                }
            }
            for t in &mesh.triangles {
                w.write_all(&[3u8])?;
                for i in t {
                    w.write_all(&i.to_le_bytes())?;
                }
            }
        }
        MeshFormat::Obj => {
            writeln!(w, "# {comment}")?;
            for v in &mesh.vertices {
                writeln!(w, "v {} {} {}", v.x, v.y, v.z)?;
            }
            if has_normals {
                for n in &mesh.normals {
                    writeln!(w, "vn {} {} {}", n.x, n.y, n.z)?;
                }
            }
            for t in &mesh.triangles {
                let [a, b, c] = t.map(|i| i as u64 + 1);
                if has_normals {
                    writeln!(w, "f {a}//{a} {b}//{b} {c}//{c}")?;
                } else {
                    writeln!(w, "f {a} {b} {c}")?;
                }
            }
        }
    }
    w.flush()
}

struct ExportMesh {
    /// Folder below the run's output directory.
    folder: PathBuf,
    format: MeshFormat,
    frame: u64,
}

impl Node for ExportMesh {
    fn process(&mut self, ctx: &mut ProcessContext<'_>) -> Result<(), NodeError> {
        let Some(mesh) = ctx.mesh("mesh") else {
            return Ok(()); // nothing produced yet (a slower upstream)
        };
        // A run without an output directory (in memory, validation) writes nothing.
        let Some(out) = ctx.out_dir() else {
            return Ok(());
        };
        let dir = out.join(&self.folder);
        if self.frame == 0 {
            std::fs::create_dir_all(&dir).map_err(|e| {
                NodeError::io(format!("cannot create mesh folder {}", dir.display()), e)
            })?;
        }
        self.frame += 1;
        let path = dir.join(format!(
            "frame_{:04}.{}",
            self.frame,
            self.format.extension()
        ));
        let comment = format!(
            "ferroflow mesh, frame {}, step {}, time {} s, metres",
            self.frame, ctx.step, ctx.time
        );
        write_mesh(&path, mesh, self.format, &comment)
            .map_err(|e| NodeError::io(format!("cannot write mesh {}", path.display()), e))
    }
}

/// Registers `export_mesh`.
pub fn register(r: &mut Registry) {
    let info = NodeTypeInfo::new(
        "export_mesh",
        "Writes each mesh it receives as a numbered file OUT/<folder>/frame_0001.<format> (binary PLY or OBJ), a sequence Blender, Houdini and ParaView import; writes nothing when the run has no output directory.",
    )
    .input(PortSpec::new("mesh", StreamType::Mesh, "the mesh to write").unit("m"))
    .param(ParamSpec::choice("format", &["ply", "obj"], "ply", "ply: binary little-endian PLY with normals; obj: Wavefront OBJ with normals").constant())
    .param(ParamSpec::string("folder", "meshes", "folder below the run's output directory").constant());
    r.register_fn(info, |p, _ctx| {
        let folder = p.str("folder");
        if folder.is_empty()
            || Path::new(folder).is_absolute()
            || folder.split(['/', '\\']).any(|s| s == "..")
        {
            return Err(NodeError::param(
                "folder",
                format!("`{folder}` must be a non-empty relative path inside the output directory"),
            ));
        }
        Ok(Box::new(ExportMesh {
            folder: PathBuf::from(folder),
            format: if p.str("format") == "obj" {
                MeshFormat::Obj
            } else {
                MeshFormat::Ply
            },
            frame: 0,
        }))
    });
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    fn tetra() -> Mesh {
        Mesh {
            vertices: vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z],
            normals: vec![Vec3::splat(-1.0).normalize(), Vec3::X, Vec3::Y, Vec3::Z],
            triangles: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
        }
    }

    #[test]
    fn ply_has_header_counts_and_exact_binary_size() {
        let dir = std::env::temp_dir().join(format!("ff-export-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.ply");
        write_mesh(&path, &tetra(), MeshFormat::Ply, "test").unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let end = b"end_header\n";
        let at = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
        let header = String::from_utf8_lossy(&bytes[..at]);
        assert!(header.contains("element vertex 4\n") && header.contains("element face 4\n"));
        assert_eq!(bytes.len() - at, 4 * 6 * 4 + 4 * (1 + 3 * 4));
        // The second vertex's x is 1.0.
        assert_eq!(&bytes[at + 24..at + 28], &1.0f32.to_le_bytes());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn obj_faces_are_one_based_with_normals() {
        let dir = std::env::temp_dir().join(format!("ff-export-obj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.obj");
        write_mesh(&path, &tetra(), MeshFormat::Obj, "test").unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.lines().filter(|l| l.starts_with("v ")).count(), 4);
        assert_eq!(text.lines().filter(|l| l.starts_with("vn ")).count(), 4);
        assert!(text.contains("f 1//1 3//3 2//2\n"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
