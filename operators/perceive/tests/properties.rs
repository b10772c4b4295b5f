//! Property: a TUM trajectory file of any content reads as finite poses at a finite, positive
//! rate, or fails naming the file; never a panic.

use psi_testkit::{check, mutated_text};

const TUM: &str = "# timestamp tx ty tz qx qy qz qw\n0.000 0.10 0.20 0.30 0 0 0 1\n0.033 0.11 0.20 0.30 0 0 0.0998 0.995\n0.067 0.12 0.21 0.30 0 0 0.1987 0.980\n0.100 0.13 0.21 0.31 0 0 0.2955 0.955\n";

#[test]
fn tum_files_mutated_read_as_finite_poses_or_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.tum");
    check("tum trajectory", mutated_text(TUM), |text| {
        std::fs::write(&path, &text).map_err(|e| e.to_string())?;
        match psi_perceive::output::read_tum(&path) {
            Ok((poses, fps)) => {
                let finite = poses.iter().all(|p| {
                    p.rotation
                        .iter()
                        .chain(&p.translation)
                        .all(|v| v.is_finite())
                });
                if finite && fps.is_finite() && fps > 0.0 {
                    Ok(())
                } else {
                    Err(format!("accepted non-finite poses or rate {fps}"))
                }
            }
            Err(e) if e.to_string().contains("t.tum") => Ok(()),
            Err(e) => Err(format!("the error does not name the file: {e}")),
        }
    });
}
