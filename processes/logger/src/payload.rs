//! A logged message back into the payload it was written from, whatever its encoding (CDR or
//! JSON): for `cb replay` and the tests that compare logs with what was published.

use crate::{cdr, json};
use cb_shm_types::describe::fields_of;
use cb_shm_types::ALL_TYPE_NAMES;

/// Why a logged message does not decode into its payload.
#[derive(Debug, thiserror::Error)]
pub enum PayloadError {
    /// A JSON message.
    #[error(transparent)]
    Json(#[from] json::DecodeError),
    /// A CDR message.
    #[error(transparent)]
    Cdr(#[from] cdr::DecodeError),
    /// A message encoding the logger does not write.
    #[error("message encoding `{0}` (the logger writes cdr and json)")]
    Encoding(String),
}

/// The payload type (`cb.X.vN`) a channel carries: its `type_name` metadata, else its schema's
/// name (logs written before channels carried the metadata); `None` for a channel that is not
/// a payload (`/tf`, `joint_states`, a foreign one).
pub fn type_name_of(channel: &mcap::Channel<'_>) -> Option<&'static str> {
    let name = channel
        .metadata
        .get("type_name")
        .map(String::as_str)
        .or_else(|| channel.schema.as_ref().map(|s| s.name.as_str()))?;
    ALL_TYPE_NAMES.iter().copied().find(|t| *t == name)
}

/// The payload type and bytes of a message of `channel`; `None` when the channel is not a
/// payload ([`type_name_of`]).
pub fn decode(
    channel: &mcap::Channel<'_>,
    data: &[u8],
) -> Option<Result<(&'static str, Vec<u8>), PayloadError>> {
    let type_name = type_name_of(channel)?;
    let (fields, size) = fields_of(type_name)?;
    let bytes = match channel.message_encoding.as_str() {
        cdr::MESSAGE_ENCODING => cdr::decode(data, fields, size).map_err(PayloadError::from),
        json::MESSAGE_ENCODING => json::decode(data, fields, size).map_err(PayloadError::from),
        other => Err(PayloadError::Encoding(other.to_string())),
    };
    Some(bytes.map(|b| (type_name, b)))
}
