//! Rebuilding a session cut short (`ccp recover`): a run killed mid-session (SIGKILL, power
//! lost) leaves its partial file without a summary section and with a half-written chunk at
//! its end; a disk that filled leaves one cut anywhere.
//!
//! [`recover`] walks the readable part with the reader's scan (`session::scan`: complete
//! records only, a chunk only when it decompresses and its CRC holds) and writes every record
//! it finds — header (profile, library), metadata, attachments, schemas, channels and messages,
//! with their ids, sequence numbers and times — through the `mcap` writer with the session
//! writer's options, closing a chunk wherever the source closed one. The result is a valid,
//! indexed MCAP file (summary section, chunk and message indexes, statistics); a complete
//! session comes out with the same records in the same chunks.

use super::scan::Scanner;
use super::ReadError;
use mcap::records::Record;
use std::collections::BTreeMap;
use std::io::{Seek, Write};

/// What one channel of the rebuilt session holds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChannelRecovered {
    /// Its topic.
    pub topic: String,
    /// Messages recovered.
    pub messages: u64,
    /// First and last log time recovered, ns.
    pub time_range_ns: Option<(u64, u64)>,
}

/// What [`recover`] rebuilt, and what it had to leave.
#[derive(Debug)]
pub struct Recovered {
    /// Every channel, in channel-id order, also those with no message.
    pub channels: Vec<ChannelRecovered>,
    /// Names of the metadata records, in file order (`ccp_end` is there only when the session
    /// was finished).
    pub metadata: Vec<String>,
    /// Attachments recovered.
    pub attachments: u64,
    /// Chunks of the source that were read whole.
    pub chunks: u64,
    /// Size of the input, bytes.
    pub input_bytes: u64,
    /// Bytes of the input up to the end of the last record recovered.
    pub used_bytes: u64,
    /// Why the input ended before its footer (truncated, or a corrupt record); `None` for a
    /// complete file.
    pub cut: Option<ReadError>,
}

impl Recovered {
    /// All messages recovered.
    pub fn messages(&self) -> u64 {
        self.channels.iter().map(|c| c.messages).sum()
    }

    /// First and last log time over all messages recovered, ns.
    pub fn time_range_ns(&self) -> Option<(u64, u64)> {
        self.channels
            .iter()
            .filter_map(|c| c.time_range_ns)
            .reduce(|(a, b), (c, d)| (a.min(c), b.max(d)))
    }

    /// Bytes of the input left out: the incomplete record at the tail (or everything from a
    /// corrupt record on).
    pub fn discarded_bytes(&self) -> u64 {
        self.input_bytes.saturating_sub(self.used_bytes)
    }
}

/// Why a session could not be rebuilt.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The input is not MCAP, or ends before anything could be recovered.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// The input is MCAP, but its readable part holds no channel.
    #[error("nothing to recover: {0}")]
    Nothing(String),
    /// Writing the rebuilt session failed.
    #[error("writing the recovered session: {0}")]
    Write(#[from] mcap::McapError),
}

/// Rebuilds the readable part of `bytes` into `out` as a complete MCAP file; returns what it
/// holds and `out`.
pub fn recover<W: Write + Seek>(bytes: &[u8], out: W) -> Result<(Recovered, W), RecoverError> {
    let mut scan = Scanner::new(bytes);
    let mut rebuild = Rebuild::new(bytes.len() as u64);
    let mut out = Some(out);
    let mut writer: Option<mcap::Writer<W>> = None;
    while let Some(item) = scan.next() {
        let record = match item {
            Ok(r) => r,
            Err(ReadError::NotMcap) => return Err(ReadError::NotMcap.into()),
            Err(e) => {
                rebuild.cut(e);
                break;
            }
        };
        if writer.is_none() {
            // The source's header gives the profile and library; a file without one (not
            // valid MCAP) gets the session writer's.
            let (profile, library) = match &record {
                Record::Header(h) => (h.profile.clone(), h.library.clone()),
                _ => (String::new(), default_library()),
            };
            writer = Some(open(out.take(), &profile, &library)?);
        }
        let Some(w) = writer.as_mut() else {
            return Err(RecoverError::Nothing("no MCAP writer".to_string()));
        };
        match rebuild.copy(w, record, scan.progress().chunks) {
            Ok(()) => rebuild.used_bytes = scan.progress().readable_bytes,
            Err(RecoverError::Read(e)) => {
                rebuild.cut(e);
                break;
            }
            Err(e) => return Err(e),
        }
    }
    let (Some(mut w), false) = (writer, rebuild.channels.is_empty()) else {
        return Err(RecoverError::Nothing(match &rebuild.cut {
            Some(e) => e.to_string(),
            None => "the file has no channel record".to_string(),
        }));
    };
    w.finish()?;
    if rebuild.cut.is_none() {
        rebuild.used_bytes = rebuild.input_bytes;
    }
    Ok((rebuild.into_report(scan.progress().chunks), w.into_inner()))
}

/// The writer with the session writer's options and the source's header.
fn open<W: Write + Seek>(
    out: Option<W>,
    profile: &str,
    library: &str,
) -> Result<mcap::Writer<W>, RecoverError> {
    let out = out.ok_or(RecoverError::Nothing("no output".to_string()))?;
    // zstd, whatever the source used: a rebuilt session is an archive.
    Ok(super::writer::mcap_options(false, super::Compression::Zstd)
        .profile(profile)
        .library(library)
        .create(out)?)
}

fn default_library() -> String {
    format!("ccp {} ({})", crate::FULL_VERSION, mcap::LIBRARY_IDENTIFIER)
}

/// What has been copied so far.
struct Rebuild {
    channels: BTreeMap<u16, ChannelRecovered>,
    metadata: Vec<String>,
    attachments: u64,
    input_bytes: u64,
    used_bytes: u64,
    /// The source chunk the last chunked record came from.
    chunk: Option<u64>,
    cut: Option<ReadError>,
}

impl Rebuild {
    fn new(input_bytes: u64) -> Self {
        Self {
            channels: BTreeMap::new(),
            metadata: Vec::new(),
            attachments: 0,
            input_bytes,
            used_bytes: 0,
            chunk: None,
            cut: None,
        }
    }

    fn cut(&mut self, e: ReadError) {
        if let ReadError::Corrupt { offset, .. } = &e {
            self.used_bytes = self.used_bytes.min(*offset);
        } else if let ReadError::Truncated { readable_bytes, .. } = &e {
            self.used_bytes = *readable_bytes;
        }
        self.cut = Some(e);
    }

    /// Copies one record; `chunk` is the number of source chunks opened so far.
    fn copy<W: Write + Seek>(
        &mut self,
        w: &mut mcap::Writer<W>,
        record: Record<'_>,
        chunk: u64,
    ) -> Result<(), RecoverError> {
        match record {
            Record::Schema { header, data } => {
                self.follow_chunk(w, chunk)?;
                w.add_schema_with_id(header.id, &header.name, &header.encoding, &data)?;
            }
            Record::Channel(c) => {
                self.follow_chunk(w, chunk)?;
                w.add_channel_with_id(
                    c.id,
                    c.schema_id,
                    &c.topic,
                    &c.message_encoding,
                    &c.metadata,
                )?;
                self.channels.insert(
                    c.id,
                    ChannelRecovered {
                        topic: c.topic,
                        messages: 0,
                        time_range_ns: None,
                    },
                );
            }
            Record::Message { header, data } => {
                let Some(channel) = self.channels.get_mut(&header.channel_id) else {
                    return Err(ReadError::UnknownChannel {
                        id: header.channel_id,
                    }
                    .into());
                };
                channel.messages += 1;
                super::reader::widen(&mut channel.time_range_ns, header.log_time);
                self.follow_chunk(w, chunk)?;
                w.write_to_known_channel(&header, &data)?;
            }
            Record::Metadata(m) => {
                self.metadata.push(m.name.clone());
                w.write_metadata(&m)?;
            }
            Record::Attachment { header, data, .. } => {
                self.attachments += 1;
                w.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?;
            }
            // Indexes, statistics and the like are rebuilt by the writer.
            _ => {}
        }
        Ok(())
    }

    /// Closes the output's chunk where the source's closed.
    fn follow_chunk<W: Write + Seek>(
        &mut self,
        w: &mut mcap::Writer<W>,
        chunk: u64,
    ) -> mcap::McapResult<()> {
        if self.chunk.is_some_and(|c| c != chunk) {
            w.flush()?;
        }
        self.chunk = Some(chunk);
        Ok(())
    }

    fn into_report(self, chunks: u64) -> Recovered {
        Recovered {
            channels: self.channels.into_values().collect(),
            metadata: self.metadata,
            attachments: self.attachments,
            chunks,
            input_bytes: self.input_bytes,
            used_bytes: self.used_bytes,
            cut: self.cut,
        }
    }
}
