//! Object meshes from files: OBJ, STL (ASCII or binary) and PLY (ASCII or binary), by
//! extension. Units are taken as metres; `scale` converts (0.001 for a CAD file in mm).
//!
//! ```no_run
//! let mesh = psi_geometry::meshio::load(std::path::Path::new("mug.obj"), 1.0)?;
//! # Ok::<(), psi_geometry::meshio::MeshError>(())
//! ```

use std::path::{Path, PathBuf};

use nalgebra::Point3;
use ply_rs_bw::ply::{DefaultElement, Property};

use crate::Mesh;

/// A mesh file that cannot be used; names the file.
#[derive(Debug, thiserror::Error)]
#[error("mesh `{path}`: {reason}")]
pub struct MeshError {
    pub path: PathBuf,
    pub reason: String,
}

/// Load the triangle mesh in `path`, its coordinates multiplied by `scale`.
pub fn load(path: &Path, scale: f32) -> Result<Mesh, MeshError> {
    let fail = |reason: String| MeshError {
        path: path.to_path_buf(),
        reason,
    };
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let mut mesh = match ext.as_str() {
        "obj" => {
            let options = tobj::LoadOptions {
                single_index: true,
                triangulate: true,
                ignore_points: true,
                ignore_lines: true,
            };
            let (models, _materials) =
                tobj::load_obj(path, &options).map_err(|e| fail(e.to_string()))?;
            let mut m = Mesh::default();
            for model in models {
                let base = m.vertices.len() as u32;
                m.vertices.extend(
                    model
                        .mesh
                        .positions
                        .chunks_exact(3)
                        .map(|p| Point3::new(p[0], p[1], p[2])),
                );
                m.triangles.extend(
                    model
                        .mesh
                        .indices
                        .chunks_exact(3)
                        .map(|t| [base + t[0], base + t[1], base + t[2]]),
                );
            }
            m
        }
        "stl" => {
            let mut file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
            let stl = stl_io::read_stl(&mut file)
                .map_err(|e| fail(format!("not a readable STL file: {e}")))?;
            Mesh {
                vertices: stl
                    .vertices
                    .iter()
                    .map(|v| Point3::new(v[0], v[1], v[2]))
                    .collect(),
                triangles: stl
                    .faces
                    .iter()
                    .map(|f| f.vertices.map(|i| i as u32))
                    .collect(),
            }
        }
        "ply" => {
            let file = std::fs::File::open(path).map_err(|e| fail(e.to_string()))?;
            let parser = ply_rs_bw::parser::Parser::<DefaultElement>::new();
            let ply = parser
                .read_ply(&mut std::io::BufReader::new(file))
                .map_err(|e| fail(format!("not a readable PLY file: {e}")))?;
            let num = |p: Option<&Property>| -> Option<f32> {
                Some(match p? {
                    Property::Float(v) => *v,
                    Property::Double(v) => *v as f32,
                    Property::Int(v) => *v as f32,
                    Property::Short(v) => *v as f32,
                    _ => return None,
                })
            };
            let vertices = ply
                .payload
                .get("vertex")
                .ok_or_else(|| fail("no `vertex` element".into()))?;
            let mut m = Mesh::default();
            for (i, v) in vertices.iter().enumerate() {
                let (x, y, z) = (num(v.get("x")), num(v.get("y")), num(v.get("z")));
                let (Some(x), Some(y), Some(z)) = (x, y, z) else {
                    return Err(fail(format!("vertex {i} has no numeric x, y, z")));
                };
                m.vertices.push(Point3::new(x, y, z));
            }
            for (i, f) in ply
                .payload
                .get("face")
                .map(Vec::as_slice)
                .unwrap_or(&[])
                .iter()
                .enumerate()
            {
                let list = f.get("vertex_indices").or_else(|| f.get("vertex_index"));
                let idx: Vec<u32> = match list {
                    Some(Property::ListInt(l)) => l.iter().map(|&v| v.max(0) as u32).collect(),
                    Some(Property::ListUInt(l)) => l.clone(),
                    Some(Property::ListUChar(l)) => l.iter().map(|&v| v as u32).collect(),
                    Some(Property::ListShort(l)) => l.iter().map(|&v| v.max(0) as u32).collect(),
                    Some(Property::ListUShort(l)) => l.iter().map(|&v| v as u32).collect(),
                    _ => return Err(fail(format!("face {i} has no `vertex_indices` list"))),
                };
                // Polygons as fans.
                for k in 1..idx.len().saturating_sub(1) {
                    m.triangles.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            m
        }
        other => {
            return Err(fail(format!(
                "unknown mesh format `.{other}` (obj, stl, ply)"
            )));
        }
    };
    let n = mesh.vertices.len() as u32;
    if mesh.triangles.is_empty() {
        return Err(fail("no triangles".into()));
    }
    if let Some(t) = mesh.triangles.iter().find(|t| t.iter().any(|&i| i >= n)) {
        return Err(fail(format!(
            "a triangle refers to vertex {} of {n}",
            t.iter().max().unwrap_or(&0)
        )));
    }
    if mesh
        .vertices
        .iter()
        .any(|v| !v.coords.iter().all(|c| c.is_finite()))
    {
        return Err(fail("a vertex has a non-finite coordinate".into()));
    }
    for v in &mut mesh.vertices {
        v.coords *= scale;
    }
    let (lo, hi) = mesh.bounds();
    let size = (hi - lo).max();
    if !(0.005..=2.0).contains(&size) {
        return Err(fail(format!(
            "the object is {size:.3} m across; meshes are read in metres (pass a scale, e.g. 0.001 for millimetres)"
        )));
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    const TETRA: [[f32; 3]; 4] = [
        [0.0, 0.0, 0.0],
        [0.1, 0.0, 0.0],
        [0.0, 0.1, 0.0],
        [0.0, 0.0, 0.1],
    ];

    #[test]
    fn obj_stl_and_ply_load_the_same_tetrahedron() {
        let d = tempfile::tempdir().unwrap();
        let v = TETRA;
        let faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        let mut obj = String::new();
        for p in v {
            obj += &format!("v {} {} {}\n", p[0], p[1], p[2]);
        }
        for f in faces {
            obj += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
        }
        let mut stl = String::from("solid t\n");
        for f in faces {
            stl += "facet normal 0 0 0\nouter loop\n";
            for i in f {
                stl += &format!("vertex {} {} {}\n", v[i][0], v[i][1], v[i][2]);
            }
            stl += "endloop\nendfacet\n";
        }
        stl += "endsolid t\n";
        let mut ply = String::from(
            "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\nend_header\n",
        );
        for p in v {
            ply += &format!("{} {} {}\n", p[0], p[1], p[2]);
        }
        for f in faces {
            ply += &format!("3 {} {} {}\n", f[0], f[1], f[2]);
        }
        for (name, text) in [("t.obj", obj), ("t.stl", stl), ("t.ply", ply)] {
            let m =
                load(&write(d.path(), name, &text), 1.0).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(m.triangles.len(), 4, "{name}");
            let (lo, hi) = m.bounds();
            assert!(
                (hi - lo - nalgebra::Vector3::repeat(0.1)).norm() < 1e-6,
                "{name}: bounds {lo} {hi}"
            );
        }
    }

    #[test]
    fn bad_mesh_files_name_the_file_and_the_problem() {
        let d = tempfile::tempdir().unwrap();
        let e = load(&write(d.path(), "x.gltf", "{}"), 1.0).unwrap_err();
        assert!(
            e.to_string().contains("x.gltf") && e.to_string().contains("unknown mesh format"),
            "{e}"
        );
        let e = load(
            &write(d.path(), "bad.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n"),
            1.0,
        )
        .unwrap_err();
        assert!(e.to_string().contains("bad.obj"), "{e}");
        let e = load(
            &write(
                d.path(),
                "empty.ply",
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nend_header\n",
            ),
            1.0,
        )
        .unwrap_err();
        assert!(e.to_string().contains("empty.ply"), "{e}");
        // A CAD file in millimetres read as metres is 100 m across.
        let big = "v 0 0 0\nv 100 0 0\nv 0 100 0\nf 1 2 3\n";
        let e = load(&write(d.path(), "mm.obj", big), 1.0).unwrap_err();
        assert!(e.to_string().contains("scale"), "{e}");
        assert!(load(&write(d.path(), "mm2.obj", big), 0.001).is_ok());
    }
}
