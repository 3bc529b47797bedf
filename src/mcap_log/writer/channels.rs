//! Channels of the open file: the key a producer names a channel by, and
//! the ids the file gave it.

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::Arc;

use super::super::SchemaSpec;
use super::state::OpenFile;

/// A channel as the producer names it: topic, message encoding, schema.
#[derive(Clone)]
pub(super) struct ChannelKey {
    pub(super) topic: String,
    pub(super) message_encoding: String,
    pub(super) schema: Option<Arc<SchemaSpec>>,
}

fn same_schema(a: &Option<Arc<SchemaSpec>>, b: &Option<Arc<SchemaSpec>>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(a), Some(b)) => Arc::ptr_eq(a, b) || **a == **b,
        _ => false,
    }
}

/// One channel of the open file.
pub(super) struct ChannelSlot {
    pub(super) message_encoding: String,
    pub(super) schema: Option<Arc<SchemaSpec>>,
    pub(super) id: u16,
}

/// The channel id for (topic, encoding, schema) in `f`, adding the channel
/// (to the file and to `known`) the first time.
pub(super) fn channel_id(
    f: &mut OpenFile,
    known: &mut Vec<ChannelKey>,
    topic: &str,
    message_encoding: &str,
    schema: Option<Arc<SchemaSpec>>,
) -> Result<u16, mcap::McapError> {
    if let Some(slots) = f.channels.get(topic) {
        if let Some(slot) = slots
            .iter()
            .find(|s| s.message_encoding == message_encoding && same_schema(&s.schema, &schema))
        {
            return Ok(slot.id);
        }
    }
    let key = ChannelKey {
        topic: topic.to_owned(),
        message_encoding: message_encoding.to_owned(),
        schema,
    };
    let id = register(f, &key)?;
    known.push(key);
    Ok(id)
}

/// Adds the channel `key` to the file `f` and records the id it got.
pub(super) fn register(f: &mut OpenFile, key: &ChannelKey) -> Result<u16, mcap::McapError> {
    let id = add_channel(&mut f.writer, key)?;
    f.channels
        .entry(key.topic.clone())
        .or_default()
        .push(ChannelSlot {
            message_encoding: key.message_encoding.clone(),
            schema: key.schema.clone(),
            id,
        });
    Ok(id)
}

pub(super) fn add_channel<W: Write + Seek>(
    w: &mut mcap::Writer<W>,
    key: &ChannelKey,
) -> Result<u16, mcap::McapError> {
    let schema_id = match &key.schema {
        Some(s) => w.add_schema(&s.name, &s.encoding, &s.data)?,
        None => 0,
    };
    w.add_channel(
        schema_id,
        &key.topic,
        &key.message_encoding,
        &BTreeMap::new(),
    )
}
