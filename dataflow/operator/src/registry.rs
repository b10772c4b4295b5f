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
    erased: Box<dyn ErasedDef>,
}

impl OperatorInfo {
    pub fn parse_config(&self, config: &Value) -> Result<ParsedConfig, ConfigError> {
        self.erased.parse_config(config)
    }

    pub fn build(&self, config: &ParsedConfig, info: &BuildInfo) -> Result<Instance, BoxError> {
        self.erased.build(config.as_ref(), info)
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
