//! rosbag2's sqlite3 storage: `.db3` files with the tables
//! `topics(id, name, type, serialization_format, …)`,
//! `messages(id, topic_id, timestamp, data)` and, from ROS 2 Iron on,
//! `message_definitions(topic_type, encoding, encoded_message_definition, …)`.
//!
//! Each file is opened read-only as an immutable database (a `file:` URI
//! with `immutable=1`), so sqlite takes no locks and creates no journal,
//! WAL or shared-memory file beside the bag. A bag whose recorder was
//! killed can have a WAL or hot journal beside a `.db3` that sqlite would
//! have to replay into the file; such a file is refused rather than read
//! without it.

use std::collections::HashMap;
use std::os::unix::ffi::OsStrExt as _;
use std::path::Path;

use rusqlite::types::ValueRef;
use rusqlite::{Connection, ErrorCode, OpenFlags};

use super::FoundTopic;
use crate::bag::Message;
use crate::error::{Error, Result};

/// What [`scan`] found in one file.
pub(super) struct SqliteScan {
    /// `(topics.id, topic)`, by id.
    pub topics: Vec<(i64, FoundTopic)>,
    /// The sum of every message's payload length.
    pub payload_bytes: u64,
}

/// Reads the topics, definitions and per-topic counts of `path`.
pub(super) fn scan(path: &Path) -> Result<SqliteScan> {
    let db = open(path)?;
    let sql = |e| sql_error(path, &e);
    let tables: Vec<String> = {
        let mut statement = db
            .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")
            .map_err(sql)?;
        statement
            .query_map([], |row| row.get(0))
            .map_err(sql)?
            .collect::<rusqlite::Result<_>>()
            .map_err(sql)?
    };
    for table in ["topics", "messages"] {
        if !tables.iter().any(|t| t == table) {
            return Err(Error::input(
                path,
                format!(
                    "has no `{table}` table, so it is not rosbag2 sqlite3 storage; \
                     check the bag's metadata.yaml (storage_identifier) and its files"
                ),
            ));
        }
    }
    let definitions = if tables.iter().any(|t| t == "message_definitions") {
        definitions(path, &db)?
    } else {
        HashMap::new()
    };

    let mut topics = Vec::new();
    {
        let mut statement = db
            .prepare("SELECT id, name, type, serialization_format FROM topics ORDER BY id")
            .map_err(sql)?;
        let mut rows = statement.query([]).map_err(sql)?;
        while let Some(row) = rows.next().map_err(sql)? {
            let id: i64 = row.get(0).map_err(sql)?;
            let name: String = row.get(1).map_err(sql)?;
            let type_name: String = row.get(2).map_err(sql)?;
            let serialization: String = row.get(3).map_err(sql)?;
            if serialization != "cdr" {
                return Err(Error::input(
                    path,
                    format!(
                        "topic {name} is serialised as `{serialization}`, not `cdr`; \
                         only ROS 2 (CDR) topics can be imported"
                    ),
                ));
            }
            if name.is_empty() || type_name.is_empty() {
                return Err(Error::input(
                    path,
                    format!(
                        "topic id {id} has no name or no type in the topics table; \
                         the file is damaged"
                    ),
                ));
            }
            let definition = definitions.get(&type_name).cloned().unwrap_or_default();
            topics.push((
                id,
                FoundTopic {
                    name,
                    type_name,
                    definition,
                    messages: Some(0),
                },
            ));
        }
    }

    // One pass over the table's leaves: `LENGTH` of a BLOB is read from the
    // record header, so the payloads themselves are not read.
    let mut payload_bytes = 0u64;
    let mut statement = db
        .prepare("SELECT topic_id, COUNT(*), SUM(LENGTH(data)) FROM messages GROUP BY topic_id")
        .map_err(sql)?;
    let mut rows = statement.query([]).map_err(sql)?;
    while let Some(row) = rows.next().map_err(sql)? {
        let topic_id: i64 = row.get(0).map_err(sql)?;
        let count: i64 = row.get(1).map_err(sql)?;
        let bytes: Option<i64> = row.get(2).map_err(sql)?;
        let Some((_, topic)) = topics.iter_mut().find(|(id, _)| *id == topic_id) else {
            return Err(Error::input(
                path,
                format!(
                    "holds {count} messages on topic id {topic_id}, which its topics \
                     table does not list; the file is damaged"
                ),
            ));
        };
        topic.messages = Some(u64::try_from(count).unwrap_or(0));
        payload_bytes = payload_bytes.saturating_add(non_negative(bytes.unwrap_or(0)));
    }
    Ok(SqliteScan {
        topics,
        payload_bytes,
    })
}

/// The `ros2msg` definitions of `message_definitions`, by type.
fn definitions(path: &Path, db: &Connection) -> Result<HashMap<String, String>> {
    let sql = |e| sql_error(path, &e);
    let mut statement = db
        .prepare(
            "SELECT topic_type, encoding, encoded_message_definition \
             FROM message_definitions ORDER BY id",
        )
        .map_err(sql)?;
    let mut rows = statement.query([]).map_err(sql)?;
    let mut out = HashMap::new();
    while let Some(row) = rows.next().map_err(sql)? {
        let type_name: String = row.get(0).map_err(sql)?;
        let encoding: String = row.get(1).map_err(sql)?;
        let text: String = row.get(2).map_err(sql)?;
        if encoding == "ros2msg" {
            out.entry(type_name).or_insert(text);
        } else if !text.is_empty() {
            tracing::warn!(
                "{}: the definition of {type_name} is `{encoding}`, not `ros2msg`; it is left out",
                path.display()
            );
        }
    }
    Ok(out)
}

/// Streams the wanted messages of `path` in `timestamp` order (then
/// `id`, the insertion order); `bytes_read` runs from `base` (the earlier
/// files' bytes) to `end`, counting every message's payload, wanted or not.
///
/// The ordering query reads ids, topic ids, timestamps and lengths only;
/// each wanted payload is then fetched by id, so the ordering never holds
/// payloads (without rosbag2's `timestamp` index sqlite sorts those small
/// rows, spilling to its temporary files, not the bag's directory).
pub(super) fn read(
    path: &Path,
    topic_ids: &HashMap<i64, usize>,
    wanted: &[bool],
    base: u64,
    end: u64,
    visit: &mut dyn FnMut(Message<'_>) -> Result<()>,
) -> Result<()> {
    let db = open(path)?;
    let sql = |e| sql_error(path, &e);
    let mut order = db
        .prepare(
            "SELECT id, topic_id, timestamp, LENGTH(data) FROM messages ORDER BY timestamp, id",
        )
        .map_err(sql)?;
    let mut fetch = db
        .prepare("SELECT data FROM messages WHERE id = ?1")
        .map_err(sql)?;
    let mut rows = order.query([]).map_err(sql)?;
    let mut bytes_read = base;
    while let Some(row) = rows.next().map_err(sql)? {
        let id: i64 = row.get(0).map_err(sql)?;
        let topic_id: i64 = row.get(1).map_err(sql)?;
        let timestamp: i64 = row.get(2).map_err(sql)?;
        let length: Option<i64> = row.get(3).map_err(sql)?;
        bytes_read = bytes_read
            .saturating_add(non_negative(length.unwrap_or(0)))
            .min(end);
        let Some(&topic) = topic_ids.get(&topic_id) else {
            return Err(Error::input(
                path,
                format!(
                    "message {id} is on topic id {topic_id}, which the topics table \
                     does not list; the file is damaged"
                ),
            ));
        };
        if !wanted.get(topic).copied().unwrap_or(false) {
            continue;
        }
        let Ok(log_time_nanos) = u64::try_from(timestamp) else {
            return Err(Error::input(
                path,
                format!("message {id} has a negative timestamp ({timestamp}); the file is damaged"),
            ));
        };
        let mut payload = fetch.query([id]).map_err(sql)?;
        let Some(payload_row) = payload.next().map_err(sql)? else {
            return Err(Error::input(
                path,
                format!("message {id} could not be read back by its id; the file is damaged"),
            ));
        };
        let data = match payload_row.get_ref(0).map_err(sql)? {
            ValueRef::Blob(data) => data,
            other => {
                return Err(Error::input(
                    path,
                    format!(
                        "message {id}'s data is {:?}, not a BLOB; the file is damaged",
                        other.data_type()
                    ),
                ));
            }
        };
        visit(Message {
            topic,
            log_time_nanos,
            data,
            bytes_read,
        })?;
    }
    Ok(())
}

/// Opens `path` read-only and immutable, after checking that nothing is
/// waiting beside it to be replayed into it.
fn open(path: &Path) -> Result<Connection> {
    for suffix in ["-wal", "-journal"] {
        let mut beside = path.as_os_str().to_owned();
        beside.push(suffix);
        let beside = Path::new(&beside);
        if std::fs::metadata(beside).is_ok_and(|m| m.len() > 0) {
            return Err(Error::input(
                path,
                format!(
                    "has {} beside it: the recording was not closed and SQLite would have to \
                     change the bag to read it; copy the bag directory, open the copy's .db3 \
                     once with `sqlite3 FILE 'PRAGMA integrity_check'` and import the copy",
                    beside.display()
                ),
            ));
        }
    }
    let uri = immutable_uri(path)?;
    Connection::open_with_flags(
        uri,
        OpenFlags::SQLITE_OPEN_READ_ONLY
            | OpenFlags::SQLITE_OPEN_URI
            | OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(|e| sql_error(path, &e))
}

/// `file://` + the absolute path, percent-encoded, + `?mode=ro&immutable=1`.
fn immutable_uri(path: &Path) -> Result<String> {
    let absolute = std::path::absolute(path).map_err(|e| Error::io("resolving", path, e))?;
    let mut uri = String::from("file://");
    for &byte in absolute.as_os_str().as_bytes() {
        if byte.is_ascii_alphanumeric() || b"/-._~".contains(&byte) {
            uri.push(char::from(byte));
        } else {
            const HEX: &[u8; 16] = b"0123456789ABCDEF";
            uri.push('%');
            uri.push(char::from(HEX[usize::from(byte >> 4)]));
            uri.push(char::from(HEX[usize::from(byte & 0x0f)]));
        }
    }
    uri.push_str("?mode=ro&immutable=1");
    Ok(uri)
}

fn non_negative(n: i64) -> u64 {
    u64::try_from(n).unwrap_or(0)
}

/// An sqlite failure on `path`, in words.
fn sql_error(path: &Path, e: &rusqlite::Error) -> Error {
    match e.sqlite_error_code() {
        Some(ErrorCode::NotADatabase) => Error::input(
            path,
            "is not an SQLite database, so not rosbag2 sqlite3 storage; check the bag's \
             metadata.yaml (storage_identifier) and that the file was copied whole",
        ),
        Some(ErrorCode::DatabaseCorrupt) => Error::input(
            path,
            format!(
                "is a damaged SQLite database ({e}); a copy repaired with sqlite3's \
                 `.recover` may be importable"
            ),
        ),
        _ => Error::input(
            path,
            format!("could not be read as rosbag2 sqlite3 storage: {e}"),
        ),
    }
}
