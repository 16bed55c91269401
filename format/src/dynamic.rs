//! Messages decoded from the schema a file carries, not from types compiled into hmas: what a
//! foreign reader (Foxglove, the official MCAP readers) sees. `replay cat` prints them as
//! JSON, and `replay verify` walks two of them to name the first field in which they differ.

use crate::read::Channel;
use crate::Undecodable;
use prost_reflect::{
    DescriptorPool, DynamicMessage, MessageDescriptor, ReflectMessage, SerializeOptions, Value,
};
use std::collections::BTreeMap;

/// The message types of a file's channels, each built once from its schema record.
#[derive(Default)]
pub struct Decoder {
    types: BTreeMap<String, MessageDescriptor>,
}

impl Decoder {
    /// The message type of `channel`, from its FileDescriptorSet.
    fn descriptor(&mut self, channel: &Channel) -> Result<MessageDescriptor, Undecodable> {
        if let Some(d) = self.types.get(&channel.topic) {
            return Ok(d.clone());
        }
        let pool = DescriptorPool::decode(&channel.schema_data[..]).map_err(|cause| {
            Undecodable::Descriptors {
                topic: channel.topic.clone(),
                cause,
            }
        })?;
        let d = pool
            .get_message_by_name(&channel.schema)
            .ok_or_else(|| Undecodable::NoType {
                topic: channel.topic.clone(),
                schema: channel.schema.clone(),
            })?;
        self.types.insert(channel.topic.clone(), d.clone());
        Ok(d)
    }

    /// `body`, a message on `channel`, decoded from the channel's own schema.
    pub fn decode(
        &mut self,
        channel: &Channel,
        body: &[u8],
    ) -> Result<DynamicMessage, Undecodable> {
        let d = self.descriptor(channel)?;
        DynamicMessage::decode(d, body).map_err(|cause| Undecodable::Dynamic {
            topic: channel.topic.clone(),
            schema: channel.schema.clone(),
            cause,
        })
    }
}

/// A message as JSON, written in place with its fields in the `.proto`'s order: protobuf's
/// JSON mapping with the `.proto` field names, 64-bit integers as numbers (not strings), and
/// every field present (zeros included), so `jq` paths always resolve; an absent optional
/// field is left out.
pub struct Json<'a>(pub &'a DynamicMessage);

impl serde::Serialize for Json<'_> {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let options = SerializeOptions::new()
            .use_proto_field_name(true)
            .stringify_64_bit_integers(false)
            .skip_default_fields(false);
        self.0.serialize_with_options(s, &options)
    }
}

/// `m` as the JSON text [`Json`] writes.
fn to_json(m: &DynamicMessage) -> String {
    serde_json::to_string(&Json(m)).unwrap_or_else(|e| format!("(not representable: {e})"))
}

/// The first field in which two messages of one type differ: its path (`agents[2].u[0]`)
/// and both values.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FieldDifference {
    /// Where: field names, list indices in brackets.
    pub path: String,
    /// The value in the first message (`absent` for an unset optional field).
    pub left: String,
    /// The value in the second message.
    pub right: String,
}

/// The first field, in field-number order and depth first, in which `a` and `b` differ.
/// Floating-point values are compared bit for bit.
pub fn first_difference(a: &DynamicMessage, b: &DynamicMessage) -> Option<FieldDifference> {
    for field in a.descriptor().fields() {
        let (has_a, has_b) = (a.has_field(&field), b.has_field(&field));
        if field.supports_presence() && has_a != has_b {
            let show = |has: bool, m: &DynamicMessage| {
                if has {
                    show(&m.get_field(&field))
                } else {
                    "absent".to_string()
                }
            };
            return Some(FieldDifference {
                path: field.name().to_string(),
                left: show(has_a, a),
                right: show(has_b, b),
            });
        }
        if let Some(d) = value_difference(&a.get_field(&field), &b.get_field(&field)) {
            return Some(d.under(field.name()));
        }
    }
    None
}

impl FieldDifference {
    /// The difference seen from one level up, inside field `name`.
    fn under(mut self, name: &str) -> Self {
        self.path = if self.path.is_empty() || self.path.starts_with('[') {
            format!("{name}{}", self.path)
        } else {
            format!("{name}.{}", self.path)
        };
        self
    }
}

fn value_difference(a: &Value, b: &Value) -> Option<FieldDifference> {
    let differ = || {
        Some(FieldDifference {
            path: String::new(),
            left: show(a),
            right: show(b),
        })
    };
    match (a, b) {
        (Value::Message(x), Value::Message(y)) => first_difference(x, y),
        (Value::List(x), Value::List(y)) => {
            for (i, (u, v)) in x.iter().zip(y).enumerate() {
                if let Some(d) = value_difference(u, v) {
                    return Some(d.under(&format!("[{i}]")));
                }
            }
            (x.len() != y.len()).then(|| FieldDifference {
                path: String::new(),
                left: format!("{} elements", x.len()),
                right: format!("{} elements", y.len()),
            })
        }
        (Value::F64(x), Value::F64(y)) if x.to_bits() != y.to_bits() => differ(),
        (Value::F32(x), Value::F32(y)) if x.to_bits() != y.to_bits() => differ(),
        (Value::F64(_), Value::F64(_)) | (Value::F32(_), Value::F32(_)) => None,
        _ if a != b => differ(),
        _ => None,
    }
}

/// A value as a difference shows it: numbers in their shortest exact form, text quoted.
fn show(v: &Value) -> String {
    match v {
        Value::F64(x) => format!("{x:?}"),
        Value::F32(x) => format!("{x:?}"),
        Value::String(s) => format!("{s:?}"),
        Value::Message(m) => to_json(m),
        Value::List(l) => format!("{} elements", l.len()),
        Value::Bool(x) => x.to_string(),
        Value::I32(x) | Value::EnumNumber(x) => x.to_string(),
        Value::I64(x) => x.to_string(),
        Value::U32(x) => x.to_string(),
        Value::U64(x) => x.to_string(),
        Value::Bytes(x) => format!("{} bytes", x.len()),
        Value::Map(x) => format!("{} entries", x.len()),
    }
}
