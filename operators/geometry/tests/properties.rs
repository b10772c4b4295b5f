//! Property: a mesh file (OBJ, STL ASCII and binary, PLY ASCII and binary) damaged in any way
//! loads as a mesh with finite vertices or fails naming the file; never a panic.

use psi_testkit::{check, mutated};

const OBJ: &str = "# a tetrahedron\nv 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n";
const STL: &str = "solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 0.1 0 0\nvertex 0 0.1 0\nendloop\nendfacet\nfacet normal 0 1 0\nouter loop\nvertex 0 0 0\nvertex 0 0 0.1\nvertex 0.1 0 0\nendloop\nendfacet\nendsolid t\n";
const PLY: &str = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement face 2\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n0.1 0 0\n0 0.1 0\n0 0 0.1\n3 0 1 2\n3 0 1 3\n";

fn binary_stl() -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&2u32.to_le_bytes());
    for tri in [
        [[0.0f32, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]],
        [[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.1, 0.0, 0.0]],
    ] {
        b.extend_from_slice(&[0u8; 12]);
        for v in tri {
            for c in v {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

fn binary_ply() -> Vec<u8> {
    let mut b = b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n".to_vec();
    for v in [[0.0f32, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]] {
        for c in v {
            b.extend_from_slice(&c.to_le_bytes());
        }
    }
    b.push(3);
    for i in 0..3i32 {
        b.extend_from_slice(&i.to_le_bytes());
    }
    b
}

#[test]
fn mesh_files_mutated_load_or_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    for (name, valid) in [
        ("m.obj", OBJ.as_bytes().to_vec()),
        ("m.stl", STL.as_bytes().to_vec()),
        ("b.stl", binary_stl()),
        ("m.ply", PLY.as_bytes().to_vec()),
        ("b.ply", binary_ply()),
    ] {
        let path = dir.path().join(name);
        std::fs::write(&path, &valid).unwrap();
        psi_geometry::meshio::load(&path, 1.0).unwrap_or_else(|e| panic!("the valid {name}: {e}"));
        check(&format!("mesh file ({name})"), mutated(valid), |bytes| {
            std::fs::write(&path, &bytes).map_err(|e| e.to_string())?;
            match psi_geometry::meshio::load(&path, 1.0) {
                Ok(m) => {
                    if m.vertices.iter().all(|v| v.iter().all(|c| c.is_finite())) {
                        Ok(())
                    } else {
                        Err("a mesh with non-finite vertices".into())
                    }
                }
                Err(e) if e.to_string().contains(name) => Ok(()),
                Err(e) => Err(format!("the error does not name the file: {e}")),
            }
        });
    }
}

#[test]
fn counts_in_binary_headers_are_not_trusted() {
    let dir = tempfile::tempdir().unwrap();
    let mut stl = binary_stl();
    stl[80..84].copy_from_slice(&u32::MAX.to_le_bytes());
    let path = dir.path().join("huge.stl");
    std::fs::write(&path, &stl).unwrap();
    assert!(psi_geometry::meshio::load(&path, 1.0).is_err());
    let ply = String::from_utf8_lossy(&binary_ply())
        .replace("element vertex 3", "element vertex 4294967295");
    let path = dir.path().join("huge.ply");
    std::fs::write(&path, ply.as_bytes()).unwrap();
    assert!(psi_geometry::meshio::load(&path, 1.0).is_err());
}
