//! Graph overrides: `--set path=value` changes one value of a graph without editing its file.
//!
//! ```text
//! psi run configs/laptop.yaml --set evaluate.config.test=4
//! psi run configs/lab.yaml --set zenoh.listen=tcp/127.0.0.1:7447 --set label.workers=2
//! ```
//!
//! A path's first segment is a header key (`name`, `transport`, `zenoh`) or a node id; the
//! rest walks mappings by key (missing ones are created) and sequences by index. The value is
//! YAML (`4`, `true`, `[a, b]`, `{k: v}`, or a plain string). Where the graph holds a list and
//! the override gives one scalar (`zenoh.listen=tcp/…`), it becomes a one-element list.
//!
//! Overrides are applied to the parsed document before validation, so an overridden value is
//! checked exactly as if the file held it; a problem with it names the override
//! (`--set evaluate.config.test=abc: invalid type …`) instead of a line of the file.

use crate::diag::{Problem, override_loc};
use crate::yaml::{Key, Kind, Loc, Value};

/// Header keys an override may set; any other first segment names a node.
const HEADER_KEYS: &[&str] = &["name", "transport", "zenoh"];

/// Header keys holding lists, where a scalar override becomes a one-element list.
const LIST_KEYS: &[&str] = &["listen", "connect"];

/// One `path=value` override.
#[derive(Clone, Debug)]
pub struct Override {
    /// As the user wrote it, for messages.
    pub text: String,
    path: Vec<String>,
    value: Value,
}

/// An override that is not `path=value` with a valid path and YAML value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("override `--set {text}`: {reason}")]
pub struct OverrideError {
    pub text: String,
    pub reason: String,
}

impl Override {
    /// Parse `path=value` (the text of one `--set`).
    pub fn parse(text: &str) -> Result<Override, OverrideError> {
        let fail = |reason: &str| OverrideError {
            text: text.to_string(),
            reason: reason.to_string(),
        };
        let (path, value) = text
            .split_once('=')
            .ok_or_else(|| fail("expected `path=value`, e.g. `evaluate.config.test=4`"))?;
        let path: Vec<String> = path.trim().split('.').map(str::to_string).collect();
        if path.iter().any(|s| s.is_empty()) {
            return Err(fail(
                "the path has an empty segment (write `node.config.key`)",
            ));
        }
        if path[0] == "nodes" {
            return Err(fail(
                "`nodes` is set per node: write `<node id>.<key>`, e.g. `track.workers=2`",
            ));
        }
        let value = match Value::parse(value) {
            Ok(v) => v,
            Err(e) => {
                let first = e.to_string();
                let first = first.lines().next().unwrap_or("invalid YAML").to_string();
                return Err(fail(&format!("the value is not valid YAML: {first}")));
            }
        };
        Ok(Override {
            text: text.to_string(),
            path,
            value,
        })
    }

    /// The path, dotted.
    pub fn path(&self) -> String {
        self.path.join(".")
    }
}

fn relocate(v: &mut Value, loc: Loc) {
    v.loc = loc;
    match &mut v.kind {
        Kind::Seq(items) => items.iter_mut().for_each(|i| relocate(i, loc)),
        Kind::Map(entries) => entries.iter_mut().for_each(|(k, v)| {
            k.loc = loc;
            relocate(v, loc);
        }),
        _ => {}
    }
}

/// Apply `overrides` to the document `root`, in order; a path that leads nowhere is a problem
/// naming its override.
pub(crate) fn apply(root: &mut Value, overrides: &[Override]) -> Vec<Problem> {
    let mut problems = Vec::new();
    for (i, o) in overrides.iter().enumerate() {
        let loc = override_loc(i);
        let mut value = o.value.clone();
        relocate(&mut value, loc);
        if let Err(reason) = set(root, &o.path, value, loc) {
            problems.push(Problem {
                loc: Some(loc),
                message: reason,
                label: String::new(),
                help: None,
            });
        }
    }
    problems
}

fn set(root: &mut Value, path: &[String], value: Value, loc: Loc) -> Result<(), String> {
    let (first, rest) = path.split_first().ok_or("empty path")?;
    if HEADER_KEYS.contains(&first.as_str()) {
        return set_in(root, path, value, loc, path.len() == 2 && first == "zenoh");
    }
    let Some(Value {
        kind: Kind::Seq(nodes),
        ..
    }) = map_get_mut(root, "nodes")
    else {
        return Err("the graph has no `nodes` list".into());
    };
    let ids: Vec<String> = nodes
        .iter()
        .filter_map(|n| n.get("id").and_then(Value::as_str).map(str::to_string))
        .collect();
    let Some(node) = nodes
        .iter_mut()
        .find(|n| n.get("id").and_then(Value::as_str) == Some(first.as_str()))
    else {
        let hint = psi_operator::registry::closest(first, ids.iter().map(String::as_str))
            .map(|c| format!("; did you mean `{c}`?"))
            .unwrap_or_default();
        return Err(format!(
            "no node `{first}` (nor header key `name`, `transport`, `zenoh`){hint}"
        ));
    };
    if rest.is_empty() {
        return Err(format!(
            "give a key of node `{first}`, e.g. `{first}.config.<key>` or `{first}.workers`"
        ));
    }
    if rest[0] == "id" {
        return Err("a node's `id` cannot be overridden (its streams are named after it)".into());
    }
    set_in(node, rest, value, loc, false)
}

/// Set `path` under `at`, creating missing mappings.
fn set_in(
    at: &mut Value,
    path: &[String],
    value: Value,
    loc: Loc,
    list: bool,
) -> Result<(), String> {
    let (key, rest) = path.split_first().ok_or("empty path")?;
    if let Kind::Null = at.kind {
        at.kind = Kind::Map(Vec::new());
    }
    let slot: &mut Value = match &mut at.kind {
        Kind::Map(entries) => {
            if let Some(i) = entries.iter().position(|(k, _)| k.name == *key) {
                &mut entries[i].1
            } else {
                entries.push((
                    Key {
                        name: key.clone(),
                        loc,
                    },
                    Value {
                        loc,
                        kind: if rest.is_empty() {
                            Kind::Null
                        } else {
                            Kind::Map(Vec::new())
                        },
                    },
                ));
                let last = entries.len() - 1;
                &mut entries[last].1
            }
        }
        Kind::Seq(items) => {
            let n = items.len();
            let i: usize = key
                .parse()
                .map_err(|_| format!("`{key}` indexes a list: give a number below {n}"))?;
            items
                .get_mut(i)
                .ok_or_else(|| format!("index {i} is past the list's {n} elements"))?
        }
        _ => {
            return Err(format!(
                "`{key}` is below a value that is neither a mapping nor a list"
            ));
        }
    };
    if !rest.is_empty() {
        return set_in(slot, rest, value, loc, list);
    }
    let wrap = !matches!(value.kind, Kind::Seq(_))
        && (matches!(slot.kind, Kind::Seq(_)) || (list && LIST_KEYS.contains(&key.as_str())));
    *slot = if wrap {
        Value {
            loc,
            kind: Kind::Seq(vec![value]),
        }
    } else {
        value
    };
    Ok(())
}

fn map_get_mut<'a>(v: &'a mut Value, key: &str) -> Option<&'a mut Value> {
    match &mut v.kind {
        Kind::Map(entries) => entries
            .iter_mut()
            .find(|(k, _)| k.name == key)
            .map(|(_, v)| v),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::diag::override_index;

    fn doc() -> Value {
        Value::parse(
            "name: g\nzenoh: {listen: [tcp/127.0.0.1:1]}\nnodes:\n  - {id: a, operator: x, config: {n: 1}}\n  - {id: b, operator: y}\n",
        )
        .unwrap()
    }

    #[test]
    fn sets_node_config_creating_maps() {
        let mut d = doc();
        let o = [
            Override::parse("a.config.n=4").unwrap(),
            Override::parse("b.config.deep.k=[1, 2]").unwrap(),
        ];
        assert!(apply(&mut d, &o).is_empty());
        let nodes = d.get("nodes").unwrap();
        let a = nodes
            .index(0)
            .unwrap()
            .get("config")
            .unwrap()
            .get("n")
            .unwrap();
        assert_eq!(a.kind, Kind::Int(4));
        assert_eq!(override_index(a.loc), Some(0));
        let deep = nodes
            .index(1)
            .unwrap()
            .get("config")
            .unwrap()
            .get("deep")
            .unwrap();
        assert!(matches!(&deep.get("k").unwrap().kind, Kind::Seq(v) if v.len() == 2));
    }

    #[test]
    fn scalar_into_a_list_key_becomes_a_list() {
        let mut d = doc();
        let o = [
            Override::parse("zenoh.listen=tcp/127.0.0.1:7447").unwrap(),
            Override::parse("zenoh.connect=tcp/127.0.0.1:7448").unwrap(),
        ];
        assert!(apply(&mut d, &o).is_empty());
        let z = d.get("zenoh").unwrap();
        for key in ["listen", "connect"] {
            match &z.get(key).unwrap().kind {
                Kind::Seq(v) => assert_eq!(v.len(), 1, "{key}"),
                k => panic!("{key}: {k:?}"),
            }
        }
    }

    #[test]
    fn bad_overrides_name_themselves() {
        assert!(
            Override::parse("a.config.n")
                .unwrap_err()
                .to_string()
                .contains("path=value")
        );
        assert!(
            Override::parse("a..n=1")
                .unwrap_err()
                .reason
                .contains("empty segment")
        );
        assert!(Override::parse("nodes.0=1").is_err());
        let mut d = doc();
        let p = apply(&mut d, &[Override::parse("aa.config.n=1").unwrap()]);
        assert_eq!(p.len(), 1);
        assert!(p[0].message.contains("no node `aa`"), "{}", p[0].message);
        assert!(
            p[0].message.contains("did you mean `a`"),
            "{}",
            p[0].message
        );
        let p = apply(&mut d, &[Override::parse("a.config.n.x=1").unwrap()]);
        assert!(
            p[0].message.contains("neither a mapping nor a list"),
            "{}",
            p[0].message
        );
        let p = apply(&mut d, &[Override::parse("a.id=z").unwrap()]);
        assert!(
            p[0].message.contains("cannot be overridden"),
            "{}",
            p[0].message
        );
    }
}
