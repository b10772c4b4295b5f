//! Relative paths in a graph resolve against the graph file's folder.
//!
//! A graph names files (`out: report`, `path: demos/`, `mesh: mug.ply`); the same graph must
//! mean the same files whichever directory `psi` is started from. So while a node's `config`
//! is parsed, the folder of its graph file is the base, and a config field that is a path
//! opts in with `#[serde(deserialize_with = "psi_operator::paths::resolve")]` (or
//! [`resolve_opt`] for an `Option<PathBuf>`): a relative path is joined to the base, an
//! absolute one is kept. Outside a graph (a config built in code or a test), the base is
//! unset and paths stay as written, i.e. relative to the current directory.

use std::cell::RefCell;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Deserializer};

thread_local! {
    static BASE: RefCell<Option<PathBuf>> = const { RefCell::new(None) };
}

/// Run `f` with `base` as the folder relative config paths resolve against.
pub fn with_base<T>(base: Option<&Path>, f: impl FnOnce() -> T) -> T {
    struct Restore(Option<PathBuf>);
    impl Drop for Restore {
        fn drop(&mut self) {
            BASE.with(|b| *b.borrow_mut() = self.0.take());
        }
    }
    let before = BASE.with(|b| b.replace(base.map(Path::to_path_buf)));
    let _restore = Restore(before);
    f()
}

/// `path` against the current base (see the module docs).
pub fn resolved(path: PathBuf) -> PathBuf {
    if path.is_absolute() {
        return path;
    }
    BASE.with(|b| match &*b.borrow() {
        Some(base) => base.join(&path),
        None => path,
    })
}

/// The folder a graph file's relative paths resolve against: the file's folder, `None` for
/// a file in the current directory (or a graph that is not a file).
pub fn base_of(graph_file: &Path) -> Option<PathBuf> {
    graph_file
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map(Path::to_path_buf)
}

/// serde `deserialize_with` for a `PathBuf` config field.
pub fn resolve<'de, D: Deserializer<'de>>(d: D) -> Result<PathBuf, D::Error> {
    PathBuf::deserialize(d).map(resolved)
}

/// serde `deserialize_with` for an `Option<PathBuf>` config field (use with
/// `#[serde(default)]`).
pub fn resolve_opt<'de, D: Deserializer<'de>>(d: D) -> Result<Option<PathBuf>, D::Error> {
    Option::<PathBuf>::deserialize(d).map(|p| p.map(resolved))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Deserialize)]
    struct C {
        #[serde(deserialize_with = "resolve")]
        out: PathBuf,
        #[serde(default, deserialize_with = "resolve_opt")]
        mesh: Option<PathBuf>,
    }

    fn parse(yaml: &str) -> C {
        crate::yaml::Value::parse(yaml)
            .unwrap()
            .deserialize()
            .unwrap()
    }

    #[test]
    fn relative_paths_join_the_base_absolute_ones_stay() {
        let c = with_base(Some(Path::new("configs")), || {
            parse("{out: report, mesh: /m.ply}")
        });
        assert_eq!(c.out, Path::new("configs/report"));
        assert_eq!(c.mesh.as_deref(), Some(Path::new("/m.ply")));
        let c = parse("{out: report}");
        assert_eq!(c.out, Path::new("report"), "no base outside a graph");
        assert!(c.mesh.is_none());
    }

    #[test]
    fn base_of_a_file_is_its_folder() {
        assert_eq!(
            base_of(Path::new("configs/laptop.yaml")),
            Some(PathBuf::from("configs"))
        );
        assert_eq!(base_of(Path::new("laptop.yaml")), None);
    }
}
