//! The values the flight log's messages are built of: numbers that survive the trip
//! ([`Num`]), vectors, quaternions and the named relative state, and the JSON Schema pieces
//! that describe them.

use std::collections::BTreeMap;
use std::fmt;

use deckland_flight::types::{NX, STATE_NAMES, StateVector};
use nalgebra::Vector3;
use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::{Value, json};

/// A number as the log writes it: finite as a JSON number, otherwise by name.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Num(pub f64);

impl Serialize for Num {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let x = self.0;
        if x.is_finite() {
            s.serialize_f64(x)
        } else if x.is_nan() {
            s.serialize_str("NaN")
        } else if x > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }
}

impl<'de> Deserialize<'de> for Num {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Num;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number, or \"NaN\", \"inf\" or \"-inf\"")
            }
            fn visit_f64<E: de::Error>(self, x: f64) -> Result<Num, E> {
                Ok(Num(x))
            }
            fn visit_u64<E: de::Error>(self, x: u64) -> Result<Num, E> {
                Ok(Num(x as f64))
            }
            fn visit_i64<E: de::Error>(self, x: i64) -> Result<Num, E> {
                Ok(Num(x as f64))
            }
            fn visit_str<E: de::Error>(self, s: &str) -> Result<Num, E> {
                match s {
                    "NaN" => Ok(Num(f64::NAN)),
                    "inf" => Ok(Num(f64::INFINITY)),
                    "-inf" => Ok(Num(f64::NEG_INFINITY)),
                    _ => Err(E::invalid_value(de::Unexpected::Str(s), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// A vector by its components.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Xyz {
    pub x: Num,
    pub y: Num,
    pub z: Num,
}

impl From<&Vector3<f64>> for Xyz {
    fn from(v: &Vector3<f64>) -> Self {
        Xyz {
            x: Num(v.x),
            y: Num(v.y),
            z: Num(v.z),
        }
    }
}

impl From<Xyz> for Vector3<f64> {
    fn from(v: Xyz) -> Self {
        Vector3::new(v.x.0, v.y.0, v.z.0)
    }
}

/// A quaternion by its components (`w` the scalar part).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quat {
    pub w: Num,
    pub x: Num,
    pub y: Num,
    pub z: Num,
}

/// The relative state, each element by its name ([`STATE_NAMES`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct State(pub StateVector);

impl Serialize for State {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(Some(NX))?;
        for (k, x) in STATE_NAMES.iter().zip(self.0.iter()) {
            m.serialize_entry(k, &Num(*x))?;
        }
        m.end()
    }
}

impl<'de> Deserialize<'de> for State {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let m = BTreeMap::<String, Num>::deserialize(d)?;
        let mut s = StateVector::zeros();
        for (i, name) in STATE_NAMES.iter().enumerate().take(NX) {
            s[i] = m
                .get(*name)
                .ok_or_else(|| de::Error::custom(format!("missing state element `{name}`")))?
                .0;
        }
        Ok(State(s))
    }
}

pub(super) fn number() -> Value {
    json!({"type": ["number", "string"]})
}

pub(super) fn string() -> Value {
    json!({"type": "string"})
}

pub(super) fn integer() -> Value {
    json!({"type": "integer"})
}

pub(super) fn boolean() -> Value {
    json!({"type": "boolean"})
}

pub(super) fn object(props: &[(&str, Value)]) -> Value {
    let p: serde_json::Map<String, Value> = props
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    json!({"type": "object", "properties": p, "required": props.iter().map(|(k, _)| *k).collect::<Vec<_>>()})
}

pub(super) fn nullable(v: Value) -> Value {
    json!({"anyOf": [v, {"type": "null"}]})
}

pub(super) fn xyz() -> Value {
    object(&[("x", number()), ("y", number()), ("z", number())])
}

pub(super) fn state() -> Value {
    object(&STATE_NAMES.map(|n| (n, number())))
}

pub(super) fn t() -> (&'static str, Value) {
    ("t", number())
}

pub(super) fn n() -> (&'static str, Value) {
    ("n", integer())
}
