//! A YAML document as a tree of located values, and a serde `Deserializer` over it.
//!
//! Why not deserialize the graph file straight into structs? serde stops at the first error, but
//! a user fixing a graph wants every problem at once. So the file is read once into this tree
//! (only a YAML syntax error stops here), and then each part — the header, every node, every
//! operator `config` — is deserialized from its subtree separately, each error carrying the
//! line and column of the value that caused it.

use std::fmt;

use serde::Deserialize;
use serde::de::{self, DeserializeSeed, IntoDeserializer, MapAccess, SeqAccess, Visitor};

/// Where a value sits in its source file (1-based line and column, byte offset).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub struct Loc {
    pub line: u32,
    pub column: u32,
    pub offset: usize,
}

impl Loc {
    fn from_saphyr(l: &serde_saphyr::Location) -> Loc {
        Loc {
            line: l.line() as u32,
            column: l.column() as u32,
            offset: l.span().byte_offset().unwrap_or(0) as usize,
        }
    }
}

impl fmt::Display for Loc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.line, self.column)
    }
}

/// A YAML value with its location; mappings keep their keys' locations and order.
#[derive(Clone, Debug, PartialEq)]
pub struct Value {
    pub loc: Loc,
    pub kind: Kind,
}

#[derive(Clone, Debug, PartialEq)]
pub enum Kind {
    Null,
    Bool(bool),
    Int(i64),
    UInt(u64),
    Float(f64),
    Str(String),
    Seq(Vec<Value>),
    Map(Vec<(Key, Value)>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Key {
    pub name: String,
    pub loc: Loc,
}

impl Value {
    /// Parse a YAML document. Only syntax errors (and serde-saphyr's safety limits) fail here.
    ///
    /// Booleans follow YAML 1.2 (`true`/`false` only), so a node called `y` or `on` stays a
    /// string instead of turning into `true` as YAML 1.1 would have it.
    pub fn parse(source: &str) -> Result<Value, serde_saphyr::Error> {
        let spanned: serde_saphyr::Spanned<Kind> = serde_saphyr::from_str_with_options(
            source,
            serde_saphyr::options! { strict_booleans: true },
        )?;
        Ok(Value {
            loc: Loc::from_saphyr(&spanned.referenced),
            kind: spanned.value,
        })
    }

    /// An empty mapping located at `loc` (the default for an absent `config`).
    pub fn empty_map(loc: Loc) -> Value {
        Value {
            loc,
            kind: Kind::Map(Vec::new()),
        }
    }

    /// The value of `key` when this is a mapping.
    pub fn get(&self, key: &str) -> Option<&Value> {
        self.entry(key).map(|(_, v)| v)
    }

    /// The key and value of `key` when this is a mapping.
    pub fn entry(&self, key: &str) -> Option<(&Key, &Value)> {
        match &self.kind {
            Kind::Map(entries) => entries
                .iter()
                .find(|(k, _)| k.name == key)
                .map(|(k, v)| (k, v)),
            _ => None,
        }
    }

    /// The `i`-th element when this is a sequence.
    pub fn index(&self, i: usize) -> Option<&Value> {
        match &self.kind {
            Kind::Seq(items) => items.get(i),
            _ => None,
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match &self.kind {
            Kind::Str(s) => Some(s),
            _ => None,
        }
    }

    /// Deserialize this subtree into `T`, errors located in the source.
    pub fn deserialize<'a, T: Deserialize<'a>>(&'a self) -> Result<T, DeError> {
        T::deserialize(ValueDeserializer(self))
    }

    fn unexpected(&self) -> de::Unexpected<'_> {
        match &self.kind {
            Kind::Null => de::Unexpected::Unit,
            Kind::Bool(b) => de::Unexpected::Bool(*b),
            Kind::Int(i) => de::Unexpected::Signed(*i),
            Kind::UInt(u) => de::Unexpected::Unsigned(*u),
            Kind::Float(f) => de::Unexpected::Float(*f),
            Kind::Str(s) => de::Unexpected::Str(s),
            Kind::Seq(_) => de::Unexpected::Seq,
            Kind::Map(_) => de::Unexpected::Map,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Reading the tree from serde-saphyr.

impl<'de> Deserialize<'de> for Kind {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Kind, D::Error> {
        d.deserialize_any(KindVisitor)
    }
}

struct LocatedValue(Value);

impl<'de> Deserialize<'de> for LocatedValue {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<LocatedValue, D::Error> {
        let s = serde_saphyr::Spanned::<Kind>::deserialize(d)?;
        Ok(LocatedValue(Value {
            loc: Loc::from_saphyr(&s.referenced),
            kind: s.value,
        }))
    }
}

struct KindVisitor;

impl<'de> Visitor<'de> for KindVisitor {
    type Value = Kind;
    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("any YAML value")
    }
    fn visit_unit<E>(self) -> Result<Kind, E> {
        Ok(Kind::Null)
    }
    fn visit_none<E>(self) -> Result<Kind, E> {
        Ok(Kind::Null)
    }
    fn visit_some<D: de::Deserializer<'de>>(self, d: D) -> Result<Kind, D::Error> {
        d.deserialize_any(KindVisitor)
    }
    fn visit_bool<E>(self, v: bool) -> Result<Kind, E> {
        Ok(Kind::Bool(v))
    }
    fn visit_i64<E>(self, v: i64) -> Result<Kind, E> {
        Ok(Kind::Int(v))
    }
    fn visit_u64<E>(self, v: u64) -> Result<Kind, E> {
        Ok(match i64::try_from(v) {
            Ok(i) => Kind::Int(i),
            Err(_) => Kind::UInt(v),
        })
    }
    fn visit_f64<E>(self, v: f64) -> Result<Kind, E> {
        Ok(Kind::Float(v))
    }
    fn visit_str<E>(self, v: &str) -> Result<Kind, E> {
        Ok(Kind::Str(v.to_owned()))
    }
    fn visit_string<E>(self, v: String) -> Result<Kind, E> {
        Ok(Kind::Str(v))
    }
    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Kind, A::Error> {
        let mut items = Vec::new();
        while let Some(LocatedValue(v)) = seq.next_element()? {
            items.push(v);
        }
        Ok(Kind::Seq(items))
    }
    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Kind, A::Error> {
        let mut entries: Vec<(Key, Value)> = Vec::new();
        while let Some(key) = map.next_key::<serde_saphyr::Spanned<KeyName>>()? {
            let LocatedValue(value) = map.next_value()?;
            entries.push((
                Key {
                    name: key.value.0,
                    loc: Loc::from_saphyr(&key.referenced),
                },
                value,
            ));
        }
        Ok(Kind::Map(entries))
    }
}

/// A mapping key: any scalar, kept as its text.
struct KeyName(String);

impl<'de> Deserialize<'de> for KeyName {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<KeyName, D::Error> {
        match Kind::deserialize(d)? {
            Kind::Str(s) => Ok(KeyName(s)),
            Kind::Int(i) => Ok(KeyName(i.to_string())),
            Kind::UInt(u) => Ok(KeyName(u.to_string())),
            Kind::Float(f) => Ok(KeyName(f.to_string())),
            Kind::Bool(b) => Ok(KeyName(b.to_string())),
            Kind::Null => Ok(KeyName("null".into())),
            Kind::Seq(_) | Kind::Map(_) => Err(de::Error::custom("a mapping key must be a scalar")),
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Deserializing typed values out of the tree.

/// A deserialization error at a place in the source.
#[derive(Clone, Debug, PartialEq)]
pub struct DeError {
    pub message: String,
    pub loc: Option<Loc>,
}

impl DeError {
    fn at(mut self, loc: Loc) -> DeError {
        self.loc.get_or_insert(loc);
        self
    }
}

impl fmt::Display for DeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for DeError {}

impl de::Error for DeError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        DeError {
            message: msg.to_string(),
            loc: None,
        }
    }
}

/// `serde::Deserializer` for a [`Value`]; errors are located at the innermost value involved.
#[derive(Clone, Copy)]
pub struct ValueDeserializer<'a>(pub &'a Value);

macro_rules! forward_to_any {
    ($($m:ident)*) => {$(
        fn $m<V: Visitor<'de>>(self, v: V) -> Result<V::Value, DeError> { self.deserialize_any(v) }
    )*};
}

impl<'de> de::Deserializer<'de> for ValueDeserializer<'de> {
    type Error = DeError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        let v = self.0;
        let r = match &v.kind {
            Kind::Null => visitor.visit_unit(),
            Kind::Bool(b) => visitor.visit_bool(*b),
            Kind::Int(i) => visitor.visit_i64(*i),
            Kind::UInt(u) => visitor.visit_u64(*u),
            Kind::Float(f) => visitor.visit_f64(*f),
            Kind::Str(s) => visitor.visit_borrowed_str(s),
            Kind::Seq(items) => {
                let mut access = Seq {
                    items: items.iter(),
                };
                let out = visitor.visit_seq(&mut access)?;
                if access.items.len() > 0 {
                    return Err(de::Error::invalid_length(items.len(), &"fewer elements"));
                }
                Ok(out)
            }
            Kind::Map(entries) => visitor.visit_map(Map {
                entries: entries.iter(),
                value: None,
            }),
        };
        r.map_err(|e| e.at(v.loc))
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        match self.0.kind {
            Kind::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        }
        .map_err(|e| e.at(self.0.loc))
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, DeError> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DeError> {
        let v = self.0;
        let r = match &v.kind {
            Kind::Str(name) => visitor.visit_enum(Enum {
                name: name.clone(),
                loc: v.loc,
                content: None,
            }),
            Kind::Map(entries) if entries.len() == 1 => {
                let (key, content) = &entries[0];
                visitor.visit_enum(Enum {
                    name: key.name.clone(),
                    loc: key.loc,
                    content: Some(content),
                })
            }
            _ => Err(de::Error::invalid_type(
                v.unexpected(),
                &"a variant name or a one-entry mapping",
            )),
        };
        r.map_err(|e| e.at(v.loc))
    }

    fn deserialize_ignored_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, DeError> {
        visitor.visit_unit()
    }

    forward_to_any! {
        deserialize_bool deserialize_i8 deserialize_i16 deserialize_i32 deserialize_i64
        deserialize_u8 deserialize_u16 deserialize_u32 deserialize_u64 deserialize_f32 deserialize_f64
        deserialize_char deserialize_str deserialize_string deserialize_bytes deserialize_byte_buf
        deserialize_unit deserialize_seq deserialize_map deserialize_identifier
        deserialize_i128 deserialize_u128
    }

    fn deserialize_unit_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        v: V,
    ) -> Result<V::Value, DeError> {
        self.deserialize_any(v)
    }
    fn deserialize_tuple<V: Visitor<'de>>(self, _: usize, v: V) -> Result<V::Value, DeError> {
        self.deserialize_any(v)
    }
    fn deserialize_tuple_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        _: usize,
        v: V,
    ) -> Result<V::Value, DeError> {
        self.deserialize_any(v)
    }
    fn deserialize_struct<V: Visitor<'de>>(
        self,
        _: &'static str,
        _: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, DeError> {
        self.deserialize_any(v)
    }
}

struct Seq<'a> {
    items: std::slice::Iter<'a, Value>,
}

impl<'de> SeqAccess<'de> for &mut Seq<'de> {
    type Error = DeError;
    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, DeError> {
        match self.items.next() {
            Some(v) => seed.deserialize(ValueDeserializer(v)).map(Some),
            None => Ok(None),
        }
    }
    fn size_hint(&self) -> Option<usize> {
        Some(self.items.len())
    }
}

struct Map<'a> {
    entries: std::slice::Iter<'a, (Key, Value)>,
    value: Option<&'a Value>,
}

impl<'de> MapAccess<'de> for Map<'de> {
    type Error = DeError;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, DeError> {
        match self.entries.next() {
            Some((key, value)) => {
                self.value = Some(value);
                let k = de::value::BorrowedStrDeserializer::<DeError>::new(key.name.as_str());
                seed.deserialize(k).map(Some).map_err(|e| e.at(key.loc))
            }
            None => Ok(None),
        }
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, DeError> {
        match self.value.take() {
            Some(v) => seed.deserialize(ValueDeserializer(v)),
            None => Err(de::Error::custom("value requested before key")),
        }
    }
}

struct Enum<'a> {
    name: String,
    loc: Loc,
    content: Option<&'a Value>,
}

impl<'de> de::EnumAccess<'de> for Enum<'de> {
    type Error = DeError;
    type Variant = Variant<'de>;
    fn variant_seed<V: DeserializeSeed<'de>>(
        self,
        seed: V,
    ) -> Result<(V::Value, Variant<'de>), DeError> {
        let loc = self.loc;
        let d: de::value::StringDeserializer<DeError> = self.name.into_deserializer();
        let v = seed.deserialize(d).map_err(|e| e.at(loc))?;
        Ok((
            v,
            Variant {
                content: self.content,
                loc,
            },
        ))
    }
}

struct Variant<'a> {
    content: Option<&'a Value>,
    loc: Loc,
}

impl<'de> de::VariantAccess<'de> for Variant<'de> {
    type Error = DeError;
    fn unit_variant(self) -> Result<(), DeError> {
        match self.content {
            None
            | Some(Value {
                kind: Kind::Null, ..
            }) => Ok(()),
            Some(v) => Err(<DeError as de::Error>::custom("this variant takes no value").at(v.loc)),
        }
    }
    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<T::Value, DeError> {
        match self.content {
            Some(v) => seed.deserialize(ValueDeserializer(v)),
            None => Err(<DeError as de::Error>::custom("this variant needs a value").at(self.loc)),
        }
    }
    fn tuple_variant<V: Visitor<'de>>(self, _len: usize, visitor: V) -> Result<V::Value, DeError> {
        match self.content {
            Some(v) => de::Deserializer::deserialize_seq(ValueDeserializer(v), visitor),
            None => {
                Err(<DeError as de::Error>::custom("this variant needs a sequence").at(self.loc))
            }
        }
    }
    fn struct_variant<V: Visitor<'de>>(
        self,
        _fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, DeError> {
        match self.content {
            Some(v) => de::Deserializer::deserialize_map(ValueDeserializer(v), visitor),
            None => {
                Err(<DeError as de::Error>::custom("this variant needs a mapping").at(self.loc))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Cfg {
        task: String,
        #[serde(default)]
        episodes: u32,
        mode: Option<Mode>,
        scale: Option<f64>,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(rename_all = "kebab-case")]
    enum Mode {
        Block,
        DropOldest,
    }

    #[test]
    fn keeps_locations_and_order() {
        let v = Value::parse("a: 1\nb:\n  c: [x, 2.5]\n").unwrap();
        let b = v.get("b").unwrap();
        assert_eq!(b.get("c").unwrap().loc.line, 3);
        let (k, _) = v.entry("b").unwrap();
        assert_eq!((k.loc.line, k.loc.column), (2, 1));
        assert_eq!(b.get("c").unwrap().index(1).unwrap().kind, Kind::Float(2.5));
    }

    #[test]
    fn unknown_field_is_located_at_its_key() {
        let v = Value::parse("task: pour\n  \nepisodes: 3\nbogus: 1\n").unwrap();
        let e = v.deserialize::<Cfg>().unwrap_err();
        assert!(e.message.contains("unknown field `bogus`"), "{}", e.message);
        assert_eq!(e.loc.map(|l| (l.line, l.column)), Some((4, 1)));
    }

    #[test]
    fn type_error_is_located_at_the_value() {
        let v = Value::parse("task: pour\nepisodes: many\n").unwrap();
        let e = v.deserialize::<Cfg>().unwrap_err();
        assert_eq!(e.loc.map(|l| (l.line, l.column)), Some((2, 11)), "{e:?}");
    }

    #[test]
    fn enums_options_and_floats_from_ints() {
        let v = Value::parse("task: t\nmode: drop-oldest\nscale: 2\n").unwrap();
        let c: Cfg = v.deserialize().unwrap();
        assert_eq!(c.mode, Some(Mode::DropOldest));
        assert_eq!(c.scale, Some(2.0));
        let v = Value::parse("task: t\nmode: sideways\n").unwrap();
        let e = v.deserialize::<Cfg>().unwrap_err();
        assert_eq!(e.loc.map(|l| l.line), Some(2));
    }

    #[test]
    fn missing_field_is_located_at_the_mapping() {
        let v = Value::parse("x:\n  episodes: 3\n").unwrap();
        let e = v.get("x").unwrap().deserialize::<Cfg>().unwrap_err();
        assert!(e.message.contains("missing field `task`"));
        assert_eq!(e.loc.map(|l| l.line), Some(2));
    }

    #[test]
    fn yaml_1_1_booleans_stay_strings() {
        let v = Value::parse("a: y\nb: on\nc: true\n").unwrap();
        assert_eq!(v.get("a").unwrap().kind, Kind::Str("y".into()));
        assert_eq!(v.get("b").unwrap().kind, Kind::Str("on".into()));
        assert_eq!(v.get("c").unwrap().kind, Kind::Bool(true));
    }

    #[test]
    fn syntax_error_fails_parse() {
        assert!(Value::parse("a: [1, 2\nb: 3\n").is_err());
    }
}
