//! The protobuf message of the transitions topic and its schema, a `FileDescriptorSet`
//! built here by hand with `prost-types` (so no `protoc` is needed at build time).
//!
//! Equivalent `.proto` (what [`file_descriptor_set`] describes; keep the two in step):
//!
//! ```proto
//! syntax = "proto3";
//! package mcqr.dataset.v1;
//!
//! enum Split { SPLIT_UNSPECIFIED = 0; SPLIT_SUPPORT = 1; SPLIT_QUERY = 2; }
//!
//! // `rows` consecutive transitions of one split; per-agent columns are row-major
//! // [row][agent][..], as in `uav_env::Transitions`.
//! message TransitionChunk {
//!   Split split = 1;
//!   uint64 first_row = 2;          // index of the first row within its split
//!   uint32 rows = 3;
//!   uint32 agents = 4;
//!   uint32 obs_dim = 5;
//!   repeated float obs = 6;        // rows × agents × obs_dim
//!   repeated uint32 actions = 7;   // rows × agents
//!   repeated float reward = 8;     // rows (shared)
//!   repeated float next_obs = 9;   // rows × agents × obs_dim
//!   repeated bool done = 10;       // rows
//!   repeated float power_w = 11;   // rows × agents, W without λ
//!   repeated bool in_risk = 12;    // rows × agents
//!   repeated bool penalty = 13;    // rows × agents
//!   repeated sint32 served = 14;   // rows × agents, −1 for none
//!   uint32 state_dim = 15;         // generic datasets: global state length (0 = none)
//!   repeated float state = 16;     // rows × state_dim
//!   repeated float next_state = 17; // rows × state_dim
//! }
//! ```
//! proto3 packs repeated scalars, so every column is one length-delimited run of bytes.
//!
//! Fields 11–14 are the UAV env's step info: a generic dataset leaves them empty. Fields
//! 15–17 exist for generic datasets only; proto3 writes neither a zero scalar nor an empty
//! packed column, so a UAV message has the bytes it had before they were added, and UAV
//! files carry the 14-field descriptor ([`file_descriptor_set_of`]`(false)`).

use prost::Message as _;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{
    DescriptorProto, EnumDescriptorProto, EnumValueDescriptorProto, FieldDescriptorProto,
    FileDescriptorProto, FileDescriptorSet,
};

/// Protobuf package of the dataset messages.
pub const PACKAGE: &str = "mcqr.dataset.v1";
/// Fully qualified name of the transitions message: the MCAP schema name.
pub const SCHEMA_NAME: &str = "mcqr.dataset.v1.TransitionChunk";
/// Topic the transitions are published on.
pub const TOPIC: &str = "/dataset/transitions";

/// Which half of a task's dataset a row belongs to (MAML's inner and outer loop data).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, prost::Enumeration)]
#[repr(i32)]
pub enum Split {
    /// Never written; a message carrying it is rejected.
    Unspecified = 0,
    /// Support set: the data of MAML's inner (adaptation) step.
    Support = 1,
    /// Query set: the data of MAML's outer (meta) step.
    Query = 2,
}

impl Split {
    /// Lower-case name as printed (`support`, `query`).
    pub fn name(self) -> &'static str {
        match self {
            Split::Unspecified => "unspecified",
            Split::Support => "support",
            Split::Query => "query",
        }
    }
}

/// One message on [`TOPIC`]: consecutive rows of one split, column by column.
#[derive(Clone, PartialEq, prost::Message)]
pub struct TransitionChunk {
    /// The split, a [`Split`] value.
    #[prost(enumeration = "Split", tag = "1")]
    pub split: i32,
    /// Index of the first row within its split.
    #[prost(uint64, tag = "2")]
    pub first_row: u64,
    /// Number of rows.
    #[prost(uint32, tag = "3")]
    pub rows: u32,
    /// Agents per row.
    #[prost(uint32, tag = "4")]
    pub agents: u32,
    /// Length of one agent's observation.
    #[prost(uint32, tag = "5")]
    pub obs_dim: u32,
    /// rows × agents × obs_dim observations before the step.
    #[prost(float, repeated, tag = "6")]
    pub obs: Vec<f32>,
    /// rows × agents actions.
    #[prost(uint32, repeated, tag = "7")]
    pub actions: Vec<u32>,
    /// rows shared rewards.
    #[prost(float, repeated, tag = "8")]
    pub reward: Vec<f32>,
    /// rows × agents × obs_dim observations after the step.
    #[prost(float, repeated, tag = "9")]
    pub next_obs: Vec<f32>,
    /// rows episode-end flags.
    #[prost(bool, repeated, tag = "10")]
    pub done: Vec<bool>,
    /// rows × agents transmit powers, W without λ.
    #[prost(float, repeated, tag = "11")]
    pub power_w: Vec<f32>,
    /// rows × agents risk-region flags.
    #[prost(bool, repeated, tag = "12")]
    pub in_risk: Vec<bool>,
    /// rows × agents penalty flags.
    #[prost(bool, repeated, tag = "13")]
    pub penalty: Vec<bool>,
    /// rows × agents served devices, −1 for none.
    #[prost(sint32, repeated, tag = "14")]
    pub served: Vec<i32>,
    /// Length of the global state (generic datasets; 0 = none stored).
    #[prost(uint32, tag = "15")]
    pub state_dim: u32,
    /// rows × state_dim global states before the step.
    #[prost(float, repeated, tag = "16")]
    pub state: Vec<f32>,
    /// rows × state_dim global states after the step.
    #[prost(float, repeated, tag = "17")]
    pub next_state: Vec<f32>,
}

fn field(name: &str, number: i32, ty: Type, repeated: bool) -> FieldDescriptorProto {
    FieldDescriptorProto {
        name: Some(name.to_string()),
        number: Some(number),
        label: Some(if repeated {
            Label::Repeated
        } else {
            Label::Optional
        } as i32),
        r#type: Some(ty as i32),
        json_name: Some(json_name(name)),
        ..Default::default()
    }
}

/// protoc's lowerCamelCase JSON name.
fn json_name(name: &str) -> String {
    let mut out = String::with_capacity(name.len());
    let mut upper = false;
    for c in name.chars() {
        if c == '_' {
            upper = true;
        } else if upper {
            out.extend(c.to_uppercase());
            upper = false;
        } else {
            out.push(c);
        }
    }
    out
}

/// The schema of UAV files: [`file_descriptor_set_of`]`(false)`.
pub fn file_descriptor_set() -> FileDescriptorSet {
    file_descriptor_set_of(false)
}

/// The schema of [`TransitionChunk`] as a `FileDescriptorSet` (what MCAP's `protobuf`
/// schema encoding expects, and what Foxglove and `mcap-protobuf-support` decode with):
/// fields 1–14, plus the state fields 15–17 when `generic` (UAV files keep the 14-field
/// descriptor, so their bytes do not change).
pub fn file_descriptor_set_of(generic: bool) -> FileDescriptorSet {
    let split_enum = EnumDescriptorProto {
        name: Some("Split".into()),
        value: ["SPLIT_UNSPECIFIED", "SPLIT_SUPPORT", "SPLIT_QUERY"]
            .iter()
            .enumerate()
            .map(|(k, n)| EnumValueDescriptorProto {
                name: Some(n.to_string()),
                number: Some(k as i32),
                ..Default::default()
            })
            .collect(),
        ..Default::default()
    };
    let mut split = field("split", 1, Type::Enum, false);
    split.type_name = Some(format!(".{PACKAGE}.Split"));
    let mut fields = vec![
        split,
        field("first_row", 2, Type::Uint64, false),
        field("rows", 3, Type::Uint32, false),
        field("agents", 4, Type::Uint32, false),
        field("obs_dim", 5, Type::Uint32, false),
        field("obs", 6, Type::Float, true),
        field("actions", 7, Type::Uint32, true),
        field("reward", 8, Type::Float, true),
        field("next_obs", 9, Type::Float, true),
        field("done", 10, Type::Bool, true),
        field("power_w", 11, Type::Float, true),
        field("in_risk", 12, Type::Bool, true),
        field("penalty", 13, Type::Bool, true),
        field("served", 14, Type::Sint32, true),
    ];
    if generic {
        fields.extend([
            field("state_dim", 15, Type::Uint32, false),
            field("state", 16, Type::Float, true),
            field("next_state", 17, Type::Float, true),
        ]);
    }
    let message = DescriptorProto {
        name: Some("TransitionChunk".into()),
        field: fields,
        ..Default::default()
    };
    FileDescriptorSet {
        file: vec![FileDescriptorProto {
            name: Some("mcqr/dataset/v1/transitions.proto".into()),
            package: Some(PACKAGE.into()),
            message_type: vec![message],
            enum_type: vec![split_enum],
            syntax: Some("proto3".into()),
            ..Default::default()
        }],
    }
}

/// [`file_descriptor_set`] encoded: the bytes of the MCAP schema record of UAV files.
pub fn schema_bytes() -> Vec<u8> {
    file_descriptor_set().encode_to_vec()
}

/// [`file_descriptor_set_of`] encoded.
pub fn schema_bytes_of(generic: bool) -> Vec<u8> {
    file_descriptor_set_of(generic).encode_to_vec()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_names_are_lower_camel_case() {
        assert_eq!(json_name("next_obs"), "nextObs");
        assert_eq!(json_name("first_row"), "firstRow");
        assert_eq!(json_name("obs"), "obs");
    }

    #[test]
    fn descriptor_names_every_message_field_once() {
        let set = file_descriptor_set();
        let msg = &set.file[0].message_type[0];
        let mut numbers: Vec<i32> = msg.field.iter().map(|f| f.number()).collect();
        numbers.sort_unstable();
        assert_eq!(numbers, (1..=14).collect::<Vec<_>>());
        let generic = file_descriptor_set_of(true);
        let mut numbers: Vec<i32> = generic.file[0].message_type[0]
            .field
            .iter()
            .map(|f| f.number())
            .collect();
        numbers.sort_unstable();
        assert_eq!(numbers, (1..=17).collect::<Vec<_>>());
        // Encoding a chunk with every field set uses exactly those tags.
        let chunk = TransitionChunk {
            split: Split::Query as i32,
            first_row: 3,
            rows: 1,
            agents: 1,
            obs_dim: 1,
            obs: vec![1.0],
            actions: vec![2],
            reward: vec![-1.0],
            next_obs: vec![2.0],
            done: vec![true],
            power_w: vec![0.5],
            in_risk: vec![true],
            penalty: vec![true],
            served: vec![-1],
            state_dim: 2,
            state: vec![0.5, 1.5],
            next_state: vec![2.5, 3.5],
        };
        let bytes = chunk.encode_to_vec();
        assert_eq!(TransitionChunk::decode(&bytes[..]).unwrap(), chunk);
        // Without a state, the new fields add no byte.
        let plain = TransitionChunk {
            state_dim: 0,
            state: vec![],
            next_state: vec![],
            ..chunk.clone()
        };
        let legacy_len = plain.encode_to_vec().len();
        assert_eq!(legacy_len, bytes.len() - 2 - 2 * (2 + 1 + 8));
    }
}
