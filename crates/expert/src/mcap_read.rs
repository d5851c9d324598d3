//! The MCAP records an episode file holds, read with every length checked against the bytes
//! that are there before anything is sliced or allocated.
//!
//! Why not mcap's own reader: mcap 0.26 (the newest release) slices an attachment's body as
//! `body[header_len..len - 4]`, so a top-level attachment record of 32–35 bytes panics inside
//! it (no CRC covers top-level records), and its string fields reserve whatever length a
//! corrupted prefix claims (up to 4 GiB) before reading. Here a record, string or map that
//! claims more bytes than remain is an error naming the record, and nothing is copied: every
//! field borrows from the input. The writer side stays mcap's.

use crc32fast::hash as crc32;

/// The 8 bytes an MCAP file starts and ends with.
pub(crate) const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Opcodes (MCAP specification, "Records").
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const ATTACHMENT: u8 = 0x09;
    pub const METADATA: u8 = 0x0C;
}

/// One record, its fields borrowed from the file (or from a decompressed chunk).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Record<'a> {
    Header,
    Footer,
    Schema {
        id: u16,
        name: &'a str,
    },
    Channel {
        id: u16,
        schema_id: u16,
        topic: &'a str,
        message_encoding: &'a str,
    },
    Message {
        channel_id: u16,
        log_time: u64,
        data: &'a [u8],
    },
    Chunk(Chunk<'a>),
    /// An attachment whose CRC (when not 0) matched.
    Attachment,
    Metadata {
        name: &'a str,
        entries: Vec<(&'a str, &'a str)>,
    },
    /// Index, statistics and summary records: tinydt reads nothing from them.
    Other,
}

/// A chunk's header and its still compressed records.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Chunk<'a> {
    pub uncompressed_size: u64,
    pub uncompressed_crc: u32,
    pub compression: &'a str,
    pub records: &'a [u8],
}

/// A cursor over one record's body (or the file) that refuses to read past its end.
struct Cursor<'a> {
    bytes: &'a [u8],
    what: &'static str,
}

impl<'a> Cursor<'a> {
    fn take(&mut self, n: u64) -> Result<&'a [u8], String> {
        let n = usize::try_from(n)
            .ok()
            .filter(|&n| n <= self.bytes.len())
            .ok_or_else(|| {
                format!(
                    "a {} record claims {n} bytes where {} remain: truncated or corrupted",
                    self.what,
                    self.bytes.len()
                )
            })?;
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let mut out = [0; N];
        out.copy_from_slice(self.take(N as u64)?);
        Ok(out)
    }

    fn u16(&mut self) -> Result<u16, String> {
        self.array().map(u16::from_le_bytes)
    }

    fn u32(&mut self) -> Result<u32, String> {
        self.array().map(u32::from_le_bytes)
    }

    fn u64(&mut self) -> Result<u64, String> {
        self.array().map(u64::from_le_bytes)
    }

    fn string(&mut self) -> Result<&'a str, String> {
        let len = self.u32()?;
        let bytes = self.take(len as u64)?;
        std::str::from_utf8(bytes)
            .map_err(|_| format!("a {} record holds a string that is not UTF-8", self.what))
    }

    /// A `u32`-length-prefixed byte run (a map's entries, a schema's data).
    fn bytes32(&mut self) -> Result<&'a [u8], String> {
        let len = self.u32()?;
        self.take(len as u64)
    }

    fn string_map(&mut self) -> Result<Vec<(&'a str, &'a str)>, String> {
        let mut inner = Cursor {
            bytes: self.bytes32()?,
            what: self.what,
        };
        let mut entries = Vec::new();
        while !inner.bytes.is_empty() {
            entries.push((inner.string()?, inner.string()?));
        }
        Ok(entries)
    }
}

/// Parses one record's body.
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    let what = match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::ATTACHMENT => "attachment",
        op::METADATA => "metadata",
        _ => return Ok(Record::Other),
    };
    let mut c = Cursor { bytes: body, what };
    Ok(match opcode {
        op::HEADER => {
            c.string()?;
            c.string()?;
            Record::Header
        }
        op::FOOTER => {
            c.take(8 + 8 + 4)?;
            Record::Footer
        }
        op::SCHEMA => {
            let id = c.u16()?;
            let name = c.string()?;
            c.string()?;
            c.bytes32()?;
            Record::Schema { id, name }
        }
        op::CHANNEL => {
            let id = c.u16()?;
            let schema_id = c.u16()?;
            let topic = c.string()?;
            let message_encoding = c.string()?;
            c.string_map()?;
            Record::Channel {
                id,
                schema_id,
                topic,
                message_encoding,
            }
        }
        op::MESSAGE => {
            let channel_id = c.u16()?;
            c.u32()?;
            let log_time = c.u64()?;
            c.u64()?;
            Record::Message {
                channel_id,
                log_time,
                data: c.bytes,
            }
        }
        op::CHUNK => chunk(&mut c)?,
        op::ATTACHMENT => {
            check_attachment(&mut c, body)?;
            Record::Attachment
        }
        _ => {
            let name = c.string()?;
            let entries = c.string_map()?;
            Record::Metadata { name, entries }
        }
    })
}

/// A chunk record's body from its start time on.
fn chunk<'a>(c: &mut Cursor<'a>) -> Result<Record<'a>, String> {
    c.u64()?;
    c.u64()?;
    let uncompressed_size = c.u64()?;
    let uncompressed_crc = c.u32()?;
    let compression = c.string()?;
    let len = c.u64()?;
    Ok(Record::Chunk(Chunk {
        uncompressed_size,
        uncompressed_crc,
        compression,
        records: c.take(len)?,
    }))
}

/// Reads an attachment record (`body`, at `c`'s start) and checks its CRC when it has one.
fn check_attachment(c: &mut Cursor<'_>, body: &[u8]) -> Result<(), String> {
    c.u64()?;
    c.u64()?;
    c.string()?;
    c.string()?;
    let len = c.u64()?;
    c.take(len)?;
    let covered = body.len() - c.bytes.len();
    let stored = c.u32()?;
    if stored != 0 && stored != crc32(&body[..covered]) {
        return Err("attachment CRC mismatch: the file is corrupted".into());
    }
    Ok(())
}

/// The records of `bytes` in order: a whole file (magic, records up to the footer, magic) when
/// `file`, else a chunk's records. Stops at the first error.
pub(crate) fn records(bytes: &[u8], file: bool) -> Records<'_> {
    Records {
        rest: bytes,
        file,
        started: !file,
        done: false,
    }
}

/// The iterator [`records`] returns.
pub(crate) struct Records<'a> {
    rest: &'a [u8],
    file: bool,
    started: bool,
    done: bool,
}

impl<'a> Records<'a> {
    fn next_record(&mut self) -> Result<Option<Record<'a>>, String> {
        if !self.started {
            if self.rest.len() < MAGIC.len() || &self.rest[..MAGIC.len()] != MAGIC {
                return Err("not an MCAP file".into());
            }
            self.rest = &self.rest[MAGIC.len()..];
            self.started = true;
        }
        if self.rest.is_empty() {
            return if self.file {
                Err("the file ends before its footer: truncated".into())
            } else {
                Ok(None)
            };
        }
        let mut c = Cursor {
            bytes: self.rest,
            what: "record",
        };
        let opcode = c.array::<1>()?[0];
        let len = c.u64()?;
        let body = c.take(len)?;
        self.rest = c.bytes;
        let record = parse(opcode, body)?;
        if record == Record::Footer && self.file {
            if self.rest != MAGIC {
                return Err("the footer is not followed by the closing magic bytes alone".into());
            }
            self.rest = &[];
            self.done = true;
        }
        Ok(Some(record))
    }
}

impl<'a> Iterator for Records<'a> {
    type Item = Result<Record<'a>, String>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        match self.next_record() {
            Ok(Some(r)) => Some(Ok(r)),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(opcode: u8, body: &[u8]) -> Vec<u8> {
        let mut out = vec![opcode];
        out.extend((body.len() as u64).to_le_bytes());
        out.extend(body);
        out
    }

    fn file(records: &[Vec<u8>]) -> Vec<u8> {
        let mut out = MAGIC.to_vec();
        for r in records {
            out.extend(r);
        }
        out.extend(record(op::FOOTER, &[0; 20]));
        out.extend(MAGIC);
        out
    }

    fn string(s: &str) -> Vec<u8> {
        let mut out = (s.len() as u32).to_le_bytes().to_vec();
        out.extend(s.as_bytes());
        out
    }

    fn read_all(bytes: &[u8]) -> Result<Vec<Record<'_>>, String> {
        records(bytes, true).collect()
    }

    #[test]
    fn a_short_attachment_is_an_error_not_a_panic() {
        // 32–35 bytes: mcap 0.26's reader slices past its end here; 36 zero bytes are a valid
        // empty attachment without a CRC.
        for len in 0..36 {
            let bytes = file(&[record(op::ATTACHMENT, &vec![0; len])]);
            let err = read_all(&bytes).unwrap_err();
            assert!(err.contains("attachment"), "{len}: {err}");
        }
        assert!(read_all(&file(&[record(op::ATTACHMENT, &[0; 36])])).is_ok());
    }

    #[test]
    fn an_attachment_with_its_crc_reads_and_a_wrong_crc_is_refused() {
        let mut body = vec![0; 16];
        body.extend(string("urdf"));
        body.extend(string("text/xml"));
        body.extend(3u64.to_le_bytes());
        body.extend(b"abc");
        let crc = crc32(&body);
        let mut good = body.clone();
        good.extend(crc.to_le_bytes());
        assert_eq!(
            read_all(&file(&[record(op::ATTACHMENT, &good)])).unwrap()[0],
            Record::Attachment
        );
        let mut bad = body;
        bad.extend((crc ^ 1).to_le_bytes());
        let err = read_all(&file(&[record(op::ATTACHMENT, &bad)])).unwrap_err();
        assert!(err.contains("CRC"), "{err}");
    }

    #[test]
    fn a_string_claiming_more_than_remains_is_refused_before_any_allocation() {
        let mut body = vec![0; 2];
        body.extend(u32::MAX.to_le_bytes());
        let err = read_all(&file(&[record(op::SCHEMA, &body)])).unwrap_err();
        assert!(
            err.contains("schema record claims 4294967295 bytes"),
            "{err}"
        );
    }

    #[test]
    fn a_record_longer_than_the_file_is_refused() {
        let mut bytes = MAGIC.to_vec();
        bytes.push(op::MESSAGE);
        bytes.extend(u64::MAX.to_le_bytes());
        assert!(read_all(&bytes).unwrap_err().contains("claims"));
    }

    #[test]
    fn metadata_and_messages_borrow_their_fields() {
        let mut meta = string("episode");
        let mut map = string("k");
        map.extend(string("v"));
        meta.extend((map.len() as u32).to_le_bytes());
        meta.extend(map);
        let mut msg = 7u16.to_le_bytes().to_vec();
        msg.extend([0; 4]);
        msg.extend(5u64.to_le_bytes());
        msg.extend([0; 8]);
        msg.extend(b"{}");
        let bytes = file(&[record(op::METADATA, &meta), record(op::MESSAGE, &msg)]);
        let all = read_all(&bytes).unwrap();
        assert_eq!(
            all[0],
            Record::Metadata {
                name: "episode",
                entries: vec![("k", "v")]
            }
        );
        assert_eq!(
            all[1],
            Record::Message {
                channel_id: 7,
                log_time: 5,
                data: b"{}"
            }
        );
        assert_eq!(all[2], Record::Footer);
    }

    #[test]
    fn the_file_must_end_with_footer_and_magic() {
        let good = file(&[]);
        assert!(read_all(&good).is_ok());
        assert!(read_all(&good[..good.len() - 1]).is_err());
        let mut longer = good.clone();
        longer.push(0);
        assert!(read_all(&longer).is_err());
        assert!(read_all(&good[..8])
            .unwrap_err()
            .contains("before its footer"));
        assert!(read_all(b"\x89MCAP1\r\n")
            .unwrap_err()
            .contains("not an MCAP"));
    }
}
