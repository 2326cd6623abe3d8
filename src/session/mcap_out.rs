//! The MCAP writer of a session: each chunk's records built in one buffer of ours and
//! compressed in one call when the chunk closes.
//!
//! The `mcap` crate's writer (which `ccp recover` still uses) writes every field of every
//! record as its own small write into its compressor: on a 4-joint protobuf session that was
//! 22 % of the writer thread's instructions in zstd's per-call entry and 18 % in the crate's
//! record writing (callgrind, docs/performance.md, "The writer's own chunks"). Here a message is one append to the open chunk's buffer
//! and one entry in its channel's message index; closing the chunk hands the whole buffer to
//! the compressor at once, hashes it once, and writes the chunk record and its message
//! indexes with one write each. Nothing is ever sought: a file and a stream get the same bytes.
//!
//! The file holds the records the crate writes for the same calls (`mcap::WriteOptions` as
//! `writer::mcap_options` sets them: chunks closed only by [`McapWriter::flush`], every
//! index, summary and CRC): the same records in the same order and the same chunks. With LZ4
//! or no compression it is the crate's file byte for byte (LZ4 fed the chunk in pieces under
//! its block size, as the crate's small writes fed it). zstd compresses each chunk in one call
//! at [`session_zstd_level`] (−3 for the default protobuf, 1 for JSON and blocks), where the
//! crate streams at level 1: other frames (each names its content size), the same records once
//! decompressed. Unit tests compare with the crate's
//! file for every compression, on session-like records in chunks of about 1 MB: the bytes for
//! LZ4 and none, the decompressed records for zstd.

use super::options::Compression;
use std::collections::BTreeMap;
use std::io::{self, Write};

type Result<T> = std::result::Result<T, mcap::McapError>;

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// A message record's bytes before its data: opcode, length, channel id, sequence, log and
/// publish time.
pub(crate) const MESSAGE_RECORD_OVERHEAD: usize = 1 + 8 + 2 + 4 + 8 + 8;

/// What LZ4 is handed at a time: less than its 64 kB block (see `McapWriter::compress`).
const LZ4_PIECE: usize = 32 * 1024;

/// zstd's level for a session's chunks: −3, one of zstd's "negative" (accelerated) levels, whose
/// literals are stored without Huffman coding. zstd compressing was most of the writer thread's
/// work (74 % of its instructions on the knee at level 1); at −3, each chunk compressed in one
/// call, the writer thread takes 31–36 % fewer instructions than at level 1 streamed, for files
/// 5–7 % larger (level −1: 13–19 % fewer, 3 % larger; docs/performance.md, "The simulation and
/// the writer faster"). The chunks are plain zstd frames whatever the level: every zstd reader
/// reads them. The `mcap` crate takes only levels ≥ 0 (`ccp recover` writes through it at
/// `writer::ZSTD_LEVEL`).
pub(crate) const SESSION_ZSTD_LEVEL: i32 = -3;

/// zstd's level for the chunks of a block session (`--encoding protobuf-block(-f32)`) and of a
/// JSON one: 1. The block encodings exist for smaller files, and their writer is cheap (a
/// quarter to 40 % of the default's instructions): at −3 an f32 block session is 6 % larger
/// (the knee's 49.4 → 52.4 bytes per joint and tick, over the 50 B goal). JSON text compresses
/// far worse at −3 (the knee's `learning:300` 54.4 → 84.5 MB, +55 %), and its writer's time is
/// the formatting.
pub(crate) const BLOCK_ZSTD_LEVEL: i32 = 1;

/// The zstd level of a session's chunks in `encoding`: −3 for the default's per-record
/// protobuf, 1 for the rest.
pub(crate) fn session_zstd_level(encoding: super::Encoding) -> i32 {
    match encoding {
        super::Encoding::Protobuf => SESSION_ZSTD_LEVEL,
        super::Encoding::ProtobufBlock
        | super::Encoding::ProtobufBlockF32
        | super::Encoding::Json => BLOCK_ZSTD_LEVEL,
    }
}

/// LZ4's level: 1, its fast mode (the number the crate passes on to LZ4, `writer::ZSTD_LEVEL`,
/// so that LZ4 chunks are the crate's bytes).
const LZ4_LEVEL: u32 = 1;

/// Little-endian serialisation of MCAP's field types into a buffer.
trait Put {
    fn u16le(&mut self, v: u16);
    fn u32le(&mut self, v: u32);
    fn u64le(&mut self, v: u64);
    /// A `String`: u32 byte length, the bytes.
    fn string(&mut self, s: &str);
    /// A `Map<string, string>`: u32 byte length of the entries, the entries.
    fn string_map(&mut self, m: &BTreeMap<String, String>);
    /// The opcode and a length to be patched by [`Put::close`]; returns where the length is.
    fn open(&mut self, op: u8) -> usize;
    /// Writes the record's length at `at` (from [`Put::open`]).
    fn close(&mut self, at: usize);
}

impl Put for Vec<u8> {
    fn u16le(&mut self, v: u16) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u32le(&mut self, v: u32) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u64le(&mut self, v: u64) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn string(&mut self, s: &str) {
        self.u32le(s.len() as u32);
        self.extend_from_slice(s.as_bytes());
    }
    fn string_map(&mut self, m: &BTreeMap<String, String>) {
        let len: usize = m.iter().map(|(k, v)| 8 + k.len() + v.len()).sum();
        self.u32le(len as u32);
        for (k, v) in m {
            self.string(k);
            self.string(v);
        }
    }
    fn open(&mut self, op: u8) -> usize {
        self.push(op);
        let at = self.len();
        self.u64le(0);
        at
    }
    fn close(&mut self, at: usize) {
        let len = (self.len() - at - 8) as u64;
        self[at..at + 8].copy_from_slice(&len.to_le_bytes());
    }
}

/// The output with its position and the CRC of everything written since the hasher was set.
struct Out<W> {
    inner: W,
    position: u64,
    crc: crc32fast::Hasher,
}

impl<W: Write> Out<W> {
    fn put(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.inner.write_all(bytes)?;
        self.crc.update(bytes);
        self.position += bytes.len() as u64;
        Ok(())
    }
}

/// A chunk's index in the summary.
struct ChunkIndex {
    start_time: u64,
    end_time: u64,
    offset: u64,
    length: u64,
    /// Channel id → file offset of its message index record.
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    compressed_size: u64,
    uncompressed_size: u64,
}

struct Schema {
    id: u16,
    name: String,
    encoding: String,
    data: Vec<u8>,
}

struct Channel {
    id: u16,
    schema_id: u16,
    topic: String,
    message_encoding: String,
    metadata: BTreeMap<String, String>,
}

/// What a finished session's summary says.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub(crate) struct Written {
    /// Messages per channel id (channels with at least one).
    pub channel_message_counts: BTreeMap<u16, u64>,
    /// Chunks written.
    pub chunk_count: u32,
}

/// Writes one MCAP file front to back (see the module's text).
pub(crate) struct McapWriter<W: Write> {
    out: Out<W>,
    /// A write failed: every later call fails too (the output keeps what it got).
    failed: bool,
    compression: Compression,
    zstd_level: i32,
    zstd: Option<zstd::bulk::Compressor<'static>>,
    /// The open chunk's uncompressed records; a chunk is open while it holds any.
    chunk: Vec<u8>,
    /// Its messages' first and last log time.
    chunk_bounds: Option<(u64, u64)>,
    /// Its message index per channel id: (log time, offset in `chunk`).
    chunk_index: Vec<Vec<(u64, u64)>>,
    /// Scratch for the compressed chunk and for records written outside chunks.
    compressed: Vec<u8>,
    scratch: Vec<u8>,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    chunk_indexes: Vec<ChunkIndex>,
    /// Serialised attachment and metadata index records (their bodies).
    attachment_indexes: Vec<Vec<u8>>,
    metadata_indexes: Vec<Vec<u8>>,
    message_bounds: Option<(u64, u64)>,
    /// Messages per channel id − 1.
    counts: Vec<u64>,
}

fn failed() -> mcap::McapError {
    mcap::McapError::AttemptedWriteAfterFailure
}

impl<W: Write> McapWriter<W> {
    /// Writes the magic and the header record (`library`, empty profile).
    pub(crate) fn new(
        inner: W,
        compression: Compression,
        zstd_level: i32,
        library: &str,
    ) -> Result<Self> {
        let mut w = Self {
            out: Out {
                inner,
                position: 0,
                crc: crc32fast::Hasher::new(),
            },
            failed: false,
            compression,
            zstd_level,
            zstd: None,
            chunk: Vec::new(),
            chunk_bounds: None,
            chunk_index: Vec::new(),
            compressed: Vec::new(),
            scratch: Vec::new(),
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk_indexes: Vec::new(),
            attachment_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            message_bounds: None,
            counts: Vec::new(),
        };
        let mut b = Vec::new();
        b.extend_from_slice(mcap::MAGIC);
        let at = b.open(op::HEADER);
        b.string("");
        b.string(library);
        b.close(at);
        w.put(&b)?;
        Ok(w)
    }

    fn check(&self) -> Result<()> {
        match self.failed {
            true => Err(failed()),
            false => Ok(()),
        }
    }

    fn put(&mut self, bytes: &[u8]) -> Result<()> {
        self.check()?;
        if let Err(e) = self.out.put(bytes) {
            // As the crate does: after a failed write the output takes nothing more.
            self.failed = true;
            return Err(e.into());
        }
        Ok(())
    }

    fn position(&self) -> Result<u64> {
        self.check()?;
        Ok(self.out.position)
    }

    /// Adds a schema (into the open chunk) and returns its id; the id of an equal one added
    /// before, if any.
    pub(crate) fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16> {
        if let Some(s) = self
            .schemas
            .iter()
            .find(|s| s.name == name && s.encoding == encoding && s.data == data)
        {
            return Ok(s.id);
        }
        let id =
            u16::try_from(self.schemas.len() + 1).map_err(|_| mcap::McapError::TooManySchemas)?;
        let s = Schema {
            id,
            name: name.to_string(),
            encoding: encoding.to_string(),
            data: data.to_vec(),
        };
        put_schema(&mut self.chunk, &s);
        self.schemas.push(s);
        Ok(id)
    }

    /// Adds a channel (into the open chunk) and returns its id; the id of an equal one added
    /// before, if any.
    pub(crate) fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        message_encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        if let Some(c) = self.channels.iter().find(|c| {
            c.schema_id == schema_id
                && c.topic == topic
                && c.message_encoding == message_encoding
                && &c.metadata == metadata
        }) {
            return Ok(c.id);
        }
        if schema_id != 0 && usize::from(schema_id) > self.schemas.len() {
            return Err(mcap::McapError::UnknownSchema(topic.to_string(), schema_id));
        }
        let id =
            u16::try_from(self.channels.len() + 1).map_err(|_| mcap::McapError::TooManyChannels)?;
        let c = Channel {
            id,
            schema_id,
            topic: topic.to_string(),
            message_encoding: message_encoding.to_string(),
            metadata: metadata.clone(),
        };
        put_channel(&mut self.chunk, &c);
        self.channels.push(c);
        self.chunk_index.push(Vec::new());
        self.counts.push(0);
        Ok(id)
    }

    /// Appends a message to the open chunk (opening one): one copy of `data`, no I/O.
    pub(crate) fn write_message(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<()> {
        self.check()?;
        let i = usize::from(channel).wrapping_sub(1);
        let (Some(index), Some(count)) = (self.chunk_index.get_mut(i), self.counts.get_mut(i))
        else {
            return Err(mcap::McapError::UnknownChannel(sequence, channel));
        };
        index.push((log_time, self.chunk.len() as u64));
        *count += 1;
        let widen = |b: Option<(u64, u64)>| match b {
            None => (log_time, log_time),
            Some((s, e)) => (s.min(log_time), e.max(log_time)),
        };
        self.chunk_bounds = Some(widen(self.chunk_bounds));
        self.message_bounds = Some(widen(self.message_bounds));

        let c = &mut self.chunk;
        c.reserve(MESSAGE_RECORD_OVERHEAD + data.len());
        c.push(op::MESSAGE);
        c.u64le((MESSAGE_RECORD_OVERHEAD - 9 + data.len()) as u64);
        c.u16le(channel);
        c.u32le(sequence);
        c.u64le(log_time);
        c.u64le(publish_time);
        c.extend_from_slice(data);
        Ok(())
    }

    /// Closes the open chunk, if any, and flushes the output.
    pub(crate) fn flush(&mut self) -> Result<()> {
        self.finish_chunk()?;
        if let Err(e) = self.out.inner.flush() {
            self.failed = true;
            return Err(e.into());
        }
        Ok(())
    }

    fn compress(&mut self) -> Result<()> {
        self.compressed.clear();
        match self.compression {
            Compression::None => self.compressed.extend_from_slice(&self.chunk),
            Compression::Zstd => {
                // One call over the whole chunk (`ZSTD_compress2`): zstd reads the buffer in
                // place, where its stream copied the chunk into its own window first and, past
                // the window's end, matched in the slower two-segment mode; knowing the size,
                // it sizes its tables for it (the frame header carries the size).
                let c = match &mut self.zstd {
                    Some(c) => c,
                    None => self
                        .zstd
                        .insert(zstd::bulk::Compressor::new(self.zstd_level)?),
                };
                self.compressed
                    .reserve(zstd::zstd_safe::compress_bound(self.chunk.len()));
                c.compress_to_buffer(&self.chunk, &mut self.compressed)?;
            }
            Compression::Lz4 => {
                let sink = std::mem::take(&mut self.compressed);
                let mut enc = lz4::EncoderBuilder::new()
                    .level(LZ4_LEVEL)
                    .block_checksum(lz4::liblz4::BlockChecksum::NoBlockChecksum)
                    .build(sink)?;
                // In pieces under LZ4's 64 kB block: then every block is compressed from the
                // frame's own input buffer, as the crate's small writes had it, which keeps the
                // frames the same bytes (a whole block handed over at once is compressed in
                // place, and LZ4 then finds other matches).
                for piece in self.chunk.chunks(LZ4_PIECE) {
                    enc.write_all(piece)?;
                }
                let (sink, result) = enc.finish();
                self.compressed = sink;
                result?;
            }
        }
        Ok(())
    }

    fn finish_chunk(&mut self) -> Result<()> {
        self.check()?;
        if self.chunk.is_empty() {
            return Ok(());
        }
        let offset = self.position()?;
        let uncompressed_crc = crc32fast::hash(&self.chunk);
        if let Err(e) = self.compress() {
            self.failed = true;
            return Err(e);
        }
        let (start_time, end_time) = self.chunk_bounds.unwrap_or((0, 0));
        let name = self.compression.mcap_name();
        let mut b = std::mem::take(&mut self.scratch);
        b.clear();
        let at = b.open(op::CHUNK);
        b.u64le(start_time);
        b.u64le(end_time);
        b.u64le(self.chunk.len() as u64);
        b.u32le(uncompressed_crc);
        b.string(name);
        b.u64le(self.compressed.len() as u64);
        let header_len = b.len();
        let record_len = (header_len - 9 + self.compressed.len()) as u64;
        b[at..at + 8].copy_from_slice(&record_len.to_le_bytes());
        let chunk_length = (header_len + self.compressed.len()) as u64;

        // The message indexes, by channel id.
        let mut index = Vec::new();
        let mut tail = Vec::new();
        let indexes_start = offset + chunk_length;
        for (i, entries) in self.chunk_index.iter_mut().enumerate() {
            if entries.is_empty() {
                continue;
            }
            let id = (i + 1) as u16;
            index.push((id, indexes_start + tail.len() as u64));
            let at = tail.open(op::MESSAGE_INDEX);
            tail.u16le(id);
            tail.u32le((entries.len() * 16) as u32);
            for &(t, o) in entries.iter() {
                tail.u64le(t);
                tail.u64le(o);
            }
            tail.close(at);
            entries.clear();
        }
        let written = self
            .put(&b)
            .and_then(|()| {
                let c = std::mem::take(&mut self.compressed);
                let r = self.put(&c);
                self.compressed = c;
                r
            })
            .and_then(|()| self.put(&tail));
        self.scratch = b;
        written?;
        self.chunk_indexes.push(ChunkIndex {
            start_time,
            end_time,
            offset,
            length: chunk_length,
            message_index_offsets: index,
            message_index_length: tail.len() as u64,
            compressed_size: self.compressed.len() as u64,
            uncompressed_size: self.chunk.len() as u64,
        });
        self.chunk.clear();
        self.chunk_bounds = None;
        Ok(())
    }

    /// Writes a metadata record (closing the open chunk first).
    pub(crate) fn write_metadata(
        &mut self,
        name: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<()> {
        self.finish_chunk()?;
        let offset = self.position()?;
        let mut b = Vec::new();
        let at = b.open(op::METADATA);
        b.string(name);
        b.string_map(metadata);
        b.close(at);
        self.put(&b)?;
        let mut i = Vec::new();
        i.u64le(offset);
        i.u64le(b.len() as u64);
        i.string(name);
        self.metadata_indexes.push(i);
        Ok(())
    }

    /// Writes an attachment record (closing the open chunk first).
    pub(crate) fn attach(
        &mut self,
        log_time: u64,
        create_time: u64,
        name: &str,
        media_type: &str,
        data: &[u8],
    ) -> Result<()> {
        self.finish_chunk()?;
        let offset = self.position()?;
        let mut b = Vec::new();
        let at = b.open(op::ATTACHMENT);
        b.u64le(log_time);
        b.u64le(create_time);
        b.string(name);
        b.string(media_type);
        b.u64le(data.len() as u64);
        b.extend_from_slice(data);
        let crc = crc32fast::hash(&b[at + 8..]);
        b.u32le(crc);
        b.close(at);
        self.put(&b)?;
        let mut i = Vec::new();
        i.u64le(offset);
        i.u64le(b.len() as u64);
        i.u64le(log_time);
        i.u64le(create_time);
        i.u64le(data.len() as u64);
        i.string(name);
        i.string(media_type);
        self.attachment_indexes.push(i);
        Ok(())
    }

    /// Closes the open chunk, writes the data end, the summary (schemas, channels,
    /// statistics, chunk, attachment and metadata indexes, summary offsets) and the footer,
    /// and flushes.
    pub(crate) fn finish(&mut self) -> Result<Written> {
        self.finish_chunk()?;
        self.check()?;
        let data_crc = self.out.crc.clone().finalize();
        let mut b = Vec::new();
        let at = b.open(op::DATA_END);
        b.u32le(data_crc);
        b.close(at);
        self.put(&b)?;

        let summary_start = self.position()?;
        let mut s = Vec::new();
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |s: &Vec<u8>, op: u8, from: usize| {
            if s.len() > from {
                groups.push((op, summary_start + from as u64, (s.len() - from) as u64));
            }
        };
        let from = s.len();
        for schema in &self.schemas {
            put_schema(&mut s, schema);
        }
        group(&s, op::SCHEMA, from);
        let from = s.len();
        for c in &self.channels {
            put_channel(&mut s, c);
        }
        group(&s, op::CHANNEL, from);

        let from = s.len();
        let at = s.open(op::STATISTICS);
        let (start, end) = self.message_bounds.unwrap_or((0, 0));
        // Channels with messages only, as the crate's statistics count them.
        let counts: BTreeMap<u16, u64> = (1u16..)
            .zip(self.counts.iter().copied())
            .filter(|&(_, n)| n > 0)
            .collect();
        s.u64le(counts.values().sum());
        s.u16le(self.schemas.len() as u16);
        s.u32le(self.channels.len() as u32);
        s.u32le(self.attachment_indexes.len() as u32);
        s.u32le(self.metadata_indexes.len() as u32);
        s.u32le(self.chunk_indexes.len() as u32);
        s.u64le(start);
        s.u64le(end);
        s.u32le((counts.len() * 10) as u32);
        for (&id, &n) in &counts {
            s.u16le(id);
            s.u64le(n);
        }
        s.close(at);
        group(&s, op::STATISTICS, from);

        let from = s.len();
        for c in &self.chunk_indexes {
            let at = s.open(op::CHUNK_INDEX);
            s.u64le(c.start_time);
            s.u64le(c.end_time);
            s.u64le(c.offset);
            s.u64le(c.length);
            s.u32le((c.message_index_offsets.len() * 10) as u32);
            for &(id, o) in &c.message_index_offsets {
                s.u16le(id);
                s.u64le(o);
            }
            s.u64le(c.message_index_length);
            s.string(self.compression.mcap_name());
            s.u64le(c.compressed_size);
            s.u64le(c.uncompressed_size);
            s.close(at);
        }
        group(&s, op::CHUNK_INDEX, from);
        for (records, opcode) in [
            (&self.attachment_indexes, op::ATTACHMENT_INDEX),
            (&self.metadata_indexes, op::METADATA_INDEX),
        ] {
            let from = s.len();
            for body in records {
                let at = s.open(opcode);
                s.extend_from_slice(body);
                s.close(at);
            }
            group(&s, opcode, from);
        }
        let offsets_start = summary_start + s.len() as u64;
        for (opcode, start, length) in groups {
            let at = s.open(op::SUMMARY_OFFSET);
            s.push(opcode);
            s.u64le(start);
            s.u64le(length);
            s.close(at);
        }
        let summary_start_field = if s.is_empty() { 0 } else { summary_start };
        // The summary CRC covers the summary and the footer up to the CRC itself.
        s.push(op::FOOTER);
        s.u64le(8 + 8 + 4);
        s.u64le(summary_start_field);
        s.u64le(offsets_start);
        let crc = crc32fast::hash(&s);
        s.u32le(crc);
        s.extend_from_slice(mcap::MAGIC);
        self.put(&s)?;
        self.flush()?;
        Ok(Written {
            channel_message_counts: counts,
            chunk_count: self.chunk_indexes.len() as u32,
        })
    }

    /// The output, as it is (after a failure: what was written before it).
    pub(crate) fn into_inner(self) -> W {
        self.out.inner
    }
}

fn put_schema(b: &mut Vec<u8>, s: &Schema) {
    let at = b.open(op::SCHEMA);
    b.u16le(s.id);
    b.string(&s.name);
    b.string(&s.encoding);
    b.u32le(s.data.len() as u32);
    b.extend_from_slice(&s.data);
    b.close(at);
}

fn put_channel(b: &mut Vec<u8>, c: &Channel) {
    let at = b.open(op::CHANNEL);
    b.u16le(c.id);
    b.u16le(c.schema_id);
    b.string(&c.topic);
    b.string(&c.message_encoding);
    b.string_map(&c.metadata);
    b.close(at);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::session::writer::{library, mcap_options, ZSTD_LEVEL};
    use std::io::Cursor;

    /// A record like a session's: protobuf-like field tags and the f64s of smooth signals
    /// (every other message), or JSON-like text of the same (the rest); a session's LZ4 and
    /// zstd find their matches in such bytes.
    fn record(i: u64) -> Vec<u8> {
        let x = i as f64 * 1e-3;
        if i.is_multiple_of(2) {
            let mut b = vec![0x08, (i % 128) as u8, 0x10, (i / 128 % 128) as u8];
            for f in 0..11u8 {
                b.push((f + 3) << 3 | 1);
                b.extend_from_slice(&(f64::from(f) + x).sin().to_le_bytes());
            }
            b
        } else {
            format!(
                "{{\"t_ns\":{},\"seq\":{i},\"joint\":\"knee\",\"phase\":{},\"theta_e_rad\":{},\"torque_cmd_nm\":{}}}",
                i * 1_000_000,
                (x % 1.1) / 1.1,
                x.sin() * 0.6,
                (2.0 * x).cos() * 40.0
            )
            .into_bytes()
        }
    }

    /// Bytes that hardly compress: small integers, and f64 mantissas.
    fn payload(i: u64, len: usize) -> Vec<u8> {
        let mut x = i.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        (0..len)
            .map(|k| {
                x ^= x << 13;
                x ^= x >> 7;
                x ^= x << 17;
                if k % 8 < 3 {
                    (i % 7) as u8
                } else {
                    x as u8
                }
            })
            .collect()
    }

    /// The same calls to both writers: the crate's (as the session writer configured it)
    /// and ours.
    fn both(compression: Compression, messages: u64) -> (Vec<u8>, Vec<u8>, Written) {
        both_at(compression, messages, ZSTD_LEVEL as i32)
    }

    /// [`both`] with our writer's zstd at `zstd_level` (the crate's stays at its level).
    fn both_at(
        compression: Compression,
        messages: u64,
        zstd_level: i32,
    ) -> (Vec<u8>, Vec<u8>, Written) {
        let meta = BTreeMap::from([("a".to_string(), "1".to_string())]);
        let joint = BTreeMap::from([("joint".to_string(), "knee".to_string())]);

        let mut theirs = mcap_options(false, compression)
            .create(Cursor::new(Vec::new()))
            .unwrap();
        theirs
            .write_metadata(&mcap::records::Metadata {
                name: "ccp".into(),
                metadata: meta.clone(),
            })
            .unwrap();
        theirs
            .attach(&mcap::Attachment {
                log_time: 5,
                create_time: 5,
                name: "model.ron".into(),
                media_type: "text/plain".into(),
                data: std::borrow::Cow::Borrowed(b"(weights: [1.0])"),
            })
            .unwrap();
        let s1 = theirs
            .add_schema("ccp.JointState", "jsonschema", b"{}")
            .unwrap();
        let s2 = theirs
            .add_schema("ccp.GaitEvent", "jsonschema", b"{ }")
            .unwrap();
        let s1b = theirs
            .add_schema("ccp.JointState", "jsonschema", b"{}")
            .unwrap();
        let c1 = theirs
            .add_channel(s1, "/joint/knee/state", "json", &joint)
            .unwrap();
        let c2 = theirs
            .add_channel(s1b, "/joint/hip/state", "json", &BTreeMap::new())
            .unwrap();
        let c3 = theirs
            .add_channel(s2, "/gait/event", "json", &BTreeMap::new())
            .unwrap();
        let _unused = theirs
            .add_channel(0, "/never", "json", &BTreeMap::new())
            .unwrap();
        theirs.flush().unwrap();

        let mut ours = McapWriter::new(Vec::new(), compression, zstd_level, &library()).unwrap();
        ours.write_metadata("ccp", &meta).unwrap();
        ours.attach(5, 5, "model.ron", "text/plain", b"(weights: [1.0])")
            .unwrap();
        assert_eq!(
            ours.add_schema("ccp.JointState", "jsonschema", b"{}")
                .unwrap(),
            s1
        );
        assert_eq!(
            ours.add_schema("ccp.GaitEvent", "jsonschema", b"{ }")
                .unwrap(),
            s2
        );
        assert_eq!(
            ours.add_schema("ccp.JointState", "jsonschema", b"{}")
                .unwrap(),
            s1b
        );
        assert_eq!(
            ours.add_channel(s1, "/joint/knee/state", "json", &joint)
                .unwrap(),
            c1
        );
        assert_eq!(
            ours.add_channel(s1b, "/joint/hip/state", "json", &BTreeMap::new())
                .unwrap(),
            c2
        );
        assert_eq!(
            ours.add_channel(s2, "/gait/event", "json", &BTreeMap::new())
                .unwrap(),
            c3
        );
        assert_eq!(
            ours.add_channel(0, "/never", "json", &BTreeMap::new())
                .unwrap(),
            _unused
        );
        ours.flush().unwrap();

        for i in 0..messages {
            let channel = [c1, c2, c1, c3][(i % 4) as usize];
            let data = match i % 3 {
                0 => payload(i, 40 + (i % 200) as usize),
                _ => record(i),
            };
            // Log times not monotonic within a chunk now and then, as JSON messages placed
            // by their time are not.
            let t = 1_000 * i + (i % 3) * 7;
            let header = mcap::records::MessageHeader {
                channel_id: channel,
                sequence: i as u32,
                log_time: t,
                publish_time: t + 1,
            };
            theirs.write_to_known_channel(&header, &data).unwrap();
            ours.write_message(channel, i as u32, t, t + 1, &data)
                .unwrap();
            if i % 6000 == 5999 {
                theirs.flush().unwrap();
                ours.flush().unwrap();
            }
        }
        let end = BTreeMap::from([("messages_written".to_string(), messages.to_string())]);
        theirs
            .write_metadata(&mcap::records::Metadata {
                name: "ccp_end".into(),
                metadata: end.clone(),
            })
            .unwrap();
        theirs.finish().unwrap();
        ours.write_metadata("ccp_end", &end).unwrap();
        let written = ours.finish().unwrap();
        (theirs.into_inner().into_inner(), ours.into_inner(), written)
    }

    /// A file's records with each chunk's records decompressed and every offset, length and
    /// CRC of the file's bytes left out (the footer, summary offsets, data end, and the chunk
    /// indexes' offsets and compressed sizes): what two files of the same records in the same
    /// chunks have in common however their chunks are compressed.
    fn records(file: &[u8]) -> Vec<String> {
        use mcap::records::Record;
        mcap::read::LinearReader::new(file)
            .unwrap()
            .filter_map(|r| match r.unwrap() {
                Record::Chunk { header: h, data } => {
                    let data = match h.compression.as_str() {
                        "zstd" => zstd::decode_all(&data[..]).unwrap(),
                        "" => data.into_owned(),
                        other => panic!("compression {other}"),
                    };
                    assert_eq!(data.len() as u64, h.uncompressed_size);
                    Some(format!(
                        "chunk {} {} {} {} {} {data:?}",
                        h.message_start_time,
                        h.message_end_time,
                        h.uncompressed_size,
                        h.uncompressed_crc,
                        h.compression
                    ))
                }
                Record::ChunkIndex(i) => Some(format!(
                    "chunk index {} {} {} {}",
                    i.message_start_time, i.message_end_time, i.uncompressed_size, i.compression
                )),
                // Where the records are in the file.
                Record::AttachmentIndex(i) => Some(format!("attachment index {}", i.name)),
                Record::MetadataIndex(i) => Some(format!("metadata index {}", i.name)),
                Record::Footer(_) | Record::SummaryOffset(_) | Record::DataEnd(_) => None,
                other => Some(format!("{other:?}")),
            })
            .collect()
    }

    #[test]
    fn the_same_bytes_as_the_mcap_crate_for_lz4_and_none_the_same_records_for_zstd() {
        // 16,000 messages of 40–240 bytes: chunks of 6,000 (≈ 1 MB, as a session's, many
        // zstd blocks of 128 kB and LZ4 blocks of 64 kB, past the wrap of either's window) and
        // a last shorter one.
        for compression in Compression::ALL {
            let (theirs, ours, written) = both(compression, 16_000);
            assert!(
                theirs.len() > 100_000,
                "{compression:?}: {} bytes",
                theirs.len()
            );
            if compression == Compression::Zstd {
                // zstd compresses each chunk in one call, the crate as a stream: other frames
                // (the content size in the header), the same records in the same chunks.
                assert_ne!(theirs, ours);
                assert_eq!(records(&theirs), records(&ours));
            } else {
                assert_eq!(theirs.len(), ours.len(), "{compression:?}: sizes differ");
                let first = theirs.iter().zip(&ours).position(|(a, b)| a != b);
                assert_eq!(first, None, "{compression:?}: first differing byte");
            }
            assert_eq!(written.chunk_count, 4, "{compression:?}");
            assert_eq!(written.channel_message_counts.values().sum::<u64>(), 16_000);
            // And the crate reads it back whole.
            let summary = mcap::Summary::read(&ours).unwrap().unwrap();
            assert_eq!(summary.stats.unwrap().message_count, 16_000);
            let n = mcap::MessageStream::new(&ours).unwrap().count();
            assert_eq!(n, 16_000);
        }
    }

    #[test]
    fn the_session_zstd_level_changes_the_frames_not_the_records() {
        let (theirs, ours, written) = both_at(Compression::Zstd, 16_000, SESSION_ZSTD_LEVEL);
        let (_, at_crate_level, _) = both(Compression::Zstd, 16_000);
        assert_eq!(written.chunk_count, 4);
        assert_ne!(
            at_crate_level, ours,
            "level {SESSION_ZSTD_LEVEL} made level {ZSTD_LEVEL}'s bytes"
        );
        assert_eq!(records(&theirs), records(&ours));
        // Each chunk one zstd frame that names its size.
        for r in mcap::read::LinearReader::new(&ours).unwrap() {
            if let mcap::records::Record::Chunk { header, data } = r.unwrap() {
                let size = zstd::zstd_safe::get_frame_content_size(&data).unwrap();
                assert_eq!(size, Some(header.uncompressed_size));
            }
        }
    }

    #[test]
    fn a_session_without_messages_is_the_crate_s_too() {
        for compression in Compression::ALL {
            let (theirs, ours, written) = both_at(compression, 0, SESSION_ZSTD_LEVEL);
            if compression == Compression::Zstd {
                assert_eq!(records(&theirs), records(&ours));
            } else {
                assert_eq!(theirs, ours, "{compression:?}");
            }
            assert_eq!(written.chunk_count, 1);
        }
    }

    struct Full(usize);
    impl Write for Full {
        fn write(&mut self, b: &[u8]) -> io::Result<usize> {
            if self.0 < b.len() {
                return Err(io::Error::other("disk full"));
            }
            self.0 -= b.len();
            Ok(b.len())
        }
        fn flush(&mut self) -> io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn after_a_failed_write_every_call_fails_and_the_output_is_handed_back() {
        let mut w =
            McapWriter::new(Full(4_000), Compression::Zstd, SESSION_ZSTD_LEVEL, "t").unwrap();
        let s = w.add_schema("s", "jsonschema", b"{}").unwrap();
        let c = w.add_channel(s, "/t", "json", &BTreeMap::new()).unwrap();
        w.flush().unwrap();
        for i in 0..2_000u64 {
            w.write_message(c, i as u32, i, i, &payload(i, 100))
                .unwrap();
        }
        assert!(matches!(w.flush(), Err(mcap::McapError::Io(_))));
        assert!(matches!(
            w.write_message(c, 0, 0, 0, b"x"),
            Err(mcap::McapError::AttemptedWriteAfterFailure)
        ));
        assert!(w.finish().is_err());
        let out = w.into_inner();
        assert!(out.0 < 4_000, "the header and first chunk were written");
    }
}
