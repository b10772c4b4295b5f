//! The built-in operators, by name.
//!
//! The `psi` binary fills one registry from every operator crate; tests make their own with
//! just the operators they need. Each entry keeps the operator's static description (ports,
//! shape) and two type-erased functions: parse a node's `config`, and build an instance from
//! the parsed config.

use std::any::Any;
use std::collections::BTreeMap;
use std::marker::PhantomData;
use std::sync::Arc;

use crate::operator::{BoxError, BuildInfo, Instance, OperatorDef, PortSpec, Shape};
use crate::yaml::{DeError, Value};

/// A parsed, validated `config`, ready for [`OperatorInfo::build`].
pub type ParsedConfig = Arc<dyn Any + Send + Sync>;

/// A config problem: where, and what.
#[derive(Debug, Clone)]
pub enum ConfigError {
    /// The config does not deserialize into the operator's config type.
    Shape(DeError),
    /// It deserializes, but the operator's own check refused it.
    Check(String),
}

/// One registered operator.
pub struct OperatorInfo {
    pub name: &'static str,
    pub summary: &'static str,
    pub shape: Shape,
    pub inputs: Vec<PortSpec>,
    pub outputs: Vec<PortSpec>,
    /// The JSON schema of the operator's `config` (see [`OperatorInfo::config_keys`]).
    pub config_schema: schemars::Schema,
    erased: Box<dyn ErasedDef>,
}

/// One key of an operator's `config`, as `psi operators NAME` lists it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ConfigKey {
    pub name: String,
    /// The value's type, in YAML terms (`integer`, `number`, `string`, `boolean`, `list of
    /// string`, a type name for a nested mapping, `a | b` for a choice).
    pub ty: String,
    /// The value used when the key is absent, as YAML; `None` where the key is required or
    /// the default is not a plain value.
    pub default: Option<String>,
    pub required: bool,
    /// The field's doc comment.
    pub doc: String,
}

impl OperatorInfo {
    pub fn parse_config(&self, config: &Value) -> Result<ParsedConfig, ConfigError> {
        self.erased.parse_config(config)
    }

    pub fn build(&self, config: &ParsedConfig, info: &BuildInfo) -> Result<Instance, BoxError> {
        self.erased.build(config.as_ref(), info)
    }

    /// Every key of the operator's `config`, in declaration order.
    pub fn config_keys(&self) -> Vec<ConfigKey> {
        let root = self.config_schema.as_value();
        let required: Vec<&str> = root
            .get("required")
            .and_then(|r| r.as_array())
            .map(|r| r.iter().filter_map(|v| v.as_str()).collect())
            .unwrap_or_default();
        let Some(props) = root.get("properties").and_then(|p| p.as_object()) else {
            return Vec::new();
        };
        props
            .iter()
            .map(|(name, p)| ConfigKey {
                name: name.clone(),
                ty: type_name(p, root),
                default: p.get("default").map(yaml_value),
                required: required.contains(&name.as_str()),
                doc: p
                    .get("description")
                    .and_then(|d| d.as_str())
                    .unwrap_or("")
                    .split_whitespace()
                    .collect::<Vec<_>>()
                    .join(" "),
            })
            .collect()
    }

    pub fn input(&self, name: &str) -> Option<&PortSpec> {
        self.inputs.iter().find(|p| p.name == name)
    }

    pub fn output(&self, name: &str) -> Option<&PortSpec> {
        self.outputs.iter().find(|p| p.name == name)
    }
}

trait ErasedDef: Send + Sync {
    fn parse_config(&self, config: &Value) -> Result<ParsedConfig, ConfigError>;
    fn build(
        &self,
        config: &(dyn Any + Send + Sync),
        info: &BuildInfo,
    ) -> Result<Instance, BoxError>;
}

struct Erased<T>(PhantomData<fn() -> T>);

impl<T: OperatorDef> ErasedDef for Erased<T> {
    fn parse_config(&self, config: &Value) -> Result<ParsedConfig, ConfigError> {
        let parsed: T::Config = config.deserialize().map_err(ConfigError::Shape)?;
        T::check(&parsed).map_err(ConfigError::Check)?;
        Ok(Arc::new(parsed))
    }

    fn build(
        &self,
        config: &(dyn Any + Send + Sync),
        info: &BuildInfo,
    ) -> Result<Instance, BoxError> {
        let config = config
            .downcast_ref::<T::Config>()
            .ok_or_else(|| format!("config of `{}` was parsed by another operator", T::NAME))?;
        T::build(config, info)
    }
}

/// Operators by name.
#[derive(Default)]
pub struct Registry {
    operators: BTreeMap<&'static str, OperatorInfo>,
}

impl Registry {
    pub fn new() -> Registry {
        Registry::default()
    }

    /// Add operator `T` (replacing any of the same name).
    pub fn register<T: OperatorDef>(&mut self) -> &mut Registry {
        self.operators.insert(
            T::NAME,
            OperatorInfo {
                name: T::NAME,
                summary: T::SUMMARY,
                shape: T::SHAPE,
                inputs: T::inputs(),
                outputs: T::outputs(),
                config_schema: schemars::SchemaGenerator::new(
                    schemars::generate::SchemaSettings::draft2020_12().with(|s| {
                        // Nested types stay named (`$ref`), so a key's type reads as a name.
                        s.inline_subschemas = false;
                    }),
                )
                .into_root_schema_for::<T::Config>(),
                erased: Box::new(Erased::<T>(PhantomData)),
            },
        );
        self
    }

    pub fn get(&self, name: &str) -> Option<&OperatorInfo> {
        self.operators.get(name)
    }

    /// All operators, sorted by name.
    pub fn iter(&self) -> impl Iterator<Item = &OperatorInfo> {
        self.operators.values()
    }

    /// The registered name closest to `name`, for "did you mean" hints.
    pub fn closest(&self, name: &str) -> Option<&'static str> {
        closest(name, self.operators.keys().copied())
    }
}

/// The candidate most similar to `name`, if any is similar enough.
pub fn closest<'a>(name: &str, candidates: impl Iterator<Item = &'a str>) -> Option<&'a str> {
    candidates
        .map(|c| (strsim::jaro_winkler(name, c), c))
        .filter(|(score, _)| *score > 0.8)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c)
}

/// A schema's type in YAML terms.
fn type_name(s: &serde_json::Value, root: &serde_json::Value) -> String {
    if let Some(r) = s.get("$ref").and_then(|r| r.as_str()) {
        let name = r.rsplit('/').next().unwrap_or(r);
        // A choice of names reads better as its choices than as its type's name.
        let def = root.get("$defs").and_then(|d| d.get(name));
        if let Some(def) = def.filter(|d| is_choice(d)) {
            return type_name(def, root);
        }
        return name.to_string();
    }
    if let Some(values) = s.get("enum").and_then(|e| e.as_array()) {
        return values
            .iter()
            .map(yaml_value)
            .collect::<Vec<_>>()
            .join(" | ");
    }
    if let Some(v) = s.get("const") {
        return yaml_value(v);
    }
    for key in ["anyOf", "oneOf"] {
        if let Some(alts) = s.get(key).and_then(|a| a.as_array()) {
            let names: Vec<String> = alts
                .iter()
                .map(|a| type_name(a, root))
                .filter(|t| t != "null")
                .collect();
            let optional = alts.iter().any(|a| type_name(a, root) == "null");
            let joined = names.join(" | ");
            return if optional {
                format!("{joined} (or null)")
            } else {
                joined
            };
        }
    }
    let one = |t: &str| match t {
        "array" => match s.get("items") {
            Some(items) => format!("list of {}", type_name(items, root)),
            None => "list".to_string(),
        },
        "object" => "mapping".to_string(),
        other => other.to_string(),
    };
    match s.get("type") {
        Some(serde_json::Value::String(t)) => one(t),
        Some(serde_json::Value::Array(ts)) => {
            let names: Vec<String> = ts
                .iter()
                .filter_map(|t| t.as_str())
                .filter(|t| *t != "null")
                .map(one)
                .collect();
            let optional = ts.iter().any(|t| t == "null");
            let joined = names.join(" | ");
            if optional {
                format!("{joined} (or null)")
            } else {
                joined
            }
        }
        _ => "any".to_string(),
    }
}

/// A schema that is a choice of constants (a unit-variant enum).
fn is_choice(s: &serde_json::Value) -> bool {
    s.get("enum").is_some()
        || ["oneOf", "anyOf"].iter().any(|k| {
            s.get(*k).and_then(|a| a.as_array()).is_some_and(|a| {
                a.iter()
                    .all(|v| v.get("const").is_some() || v.get("enum").is_some())
            })
        })
}

/// A JSON value written as YAML would (flow style).
fn yaml_value(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Null => "null".into(),
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Array(a) => {
            format!(
                "[{}]",
                a.iter().map(yaml_value).collect::<Vec<_>>().join(", ")
            )
        }
        serde_json::Value::Object(o) => format!(
            "{{{}}}",
            o.iter()
                .map(|(k, v)| format!("{k}: {}", yaml_value(v)))
                .collect::<Vec<_>>()
                .join(", ")
        ),
        serde_json::Value::Number(n) => match n.as_f64() {
            // An f32 default widened to f64 prints as 0.07999999821186066: print the f32.
            Some(f) if n.is_f64() && f64::from(f as f32) == f => (f as f32).to_string(),
            _ => n.to_string(),
        },
        other => other.to_string(),
    }
}
