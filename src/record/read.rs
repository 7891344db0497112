//! Reading our MCAP recordings back: the metadata record, state frames, metrics and events,
//! validated (a file cut short is refused, or read up to the cut when asked), and a summary.

use super::mcap_out::{METADATA_NAME, StateMsg, TOPIC_EVENTS, TOPIC_METRICS, TOPIC_STATE};
use super::{Event, MAGIC, Meta, Metrics, SCHEMA_VERSION, Snapshot};
use crate::error::{GmlgError, RecordingProblem};
use base64::Engine as _;
use std::collections::BTreeMap;
use std::path::Path;

/// A decoded recording.
#[derive(Clone, Debug)]
pub struct Recording {
    pub meta: Meta,
    /// State frames in file order.
    pub states: Vec<(StateMsg, Snapshot)>,
    pub metrics: Vec<Metrics>,
    pub events: Vec<Event>,
    /// Messages per topic (all topics, ours and others).
    pub topics: BTreeMap<String, u64>,
    pub file_bytes: u64,
    /// Set when the file ended early (`allow_truncated`): what was wrong.
    pub truncated: Option<String>,
}

pub(super) fn bad(path: &Path, msg: impl std::fmt::Display) -> GmlgError {
    GmlgError::recording(path, RecordingProblem::Invalid(msg.to_string()))
}

/// What a file that may be cut short lacks at its end: its footer record, or the closing
/// magic bytes after a complete footer (`tail`: its last 8 bytes, of `len`).
fn missing_end(len: u64, tail: &[u8], saw_footer: bool) -> Option<&'static str> {
    if !saw_footer {
        Some("an MCAP footer")
    } else if len < 16 || tail != mcap::MAGIC {
        Some("the closing MCAP magic bytes")
    } else {
        None
    }
}

/// The first and the last 8 bytes of a file of `len` bytes (shorter: what there is).
fn ends(f: &mut std::fs::File, len: u64) -> std::io::Result<(Vec<u8>, Vec<u8>)> {
    use std::io::{Read, Seek, SeekFrom};
    let mut head = Vec::new();
    (&mut *f).take(8).read_to_end(&mut head)?;
    let mut tail = Vec::new();
    f.seek(SeekFrom::Start(len.saturating_sub(8)))?;
    f.take(8).read_to_end(&mut tail)?;
    f.seek(SeekFrom::Start(0))?;
    Ok((head, tail))
}

/// Read and validate a recording. A file cut short (a run killed without warning) is an
/// error unless `allow_truncated`, which keeps every complete record before the cut.
pub fn read(path: &Path, allow_truncated: bool) -> Result<Recording, GmlgError> {
    let (file, len, tail) = open(path)?;
    // The file is streamed (one chunk at a time), but its frames are kept decoded: they must
    // fit in memory.
    let fits = |decoded: u64| {
        crate::memory::fits(decoded).map_err(|why| {
            bad(
                path,
                format!(
                    "replaying it (its frames decoded so far) {why}; record fewer grains or frames (--record-grains, --record-every)",
                )
            )
        })
    };
    let mut decoded = 0u64;
    let mut checked = 0u64;
    let mut meta: Option<Meta> = None;
    let mut channels: BTreeMap<u16, String> = BTreeMap::new();
    let mut topics: BTreeMap<String, u64> = BTreeMap::new();
    let mut states = Vec::new();
    let mut metrics = Vec::new();
    let mut events = Vec::new();
    let mut truncated = None;
    let mut saw_footer = false;
    let mut n_msg = 0u64;
    for rec in Records::new(std::io::BufReader::with_capacity(1 << 20, file)) {
        let rec = match rec {
            Ok(r) => r,
            Err(e) => {
                let msg = format!(
                    "the file is damaged or cut short after {n_msg} complete messages: {e}"
                );
                if allow_truncated {
                    truncated = Some(msg);
                    break;
                }
                return Err(GmlgError::recording(
                    path,
                    RecordingProblem::Truncated(format!("{msg} (was the run killed?)")),
                ));
            }
        };
        use mcap::records::Record;
        match rec {
            Record::Metadata(m) if m.name == METADATA_NAME => meta = Some(meta_of(path, &m)?),
            Record::Channel(c) => {
                channels.insert(c.id, c.topic.clone());
                topics.entry(c.topic).or_insert(0);
            }
            Record::Message { header, data } => {
                n_msg += 1;
                let topic = channels.get(&header.channel_id).cloned().ok_or_else(|| {
                    bad(
                        path,
                        format!(
                            "message {} uses channel {} that was never declared",
                            header.sequence, header.channel_id
                        ),
                    )
                })?;
                *topics.entry(topic.clone()).or_insert(0) += 1;
                let what = |e: serde_json::Error| {
                    bad(
                        path,
                        format!("message {} on {topic} is not valid: {e}", header.sequence),
                    )
                };
                match topic.as_str() {
                    TOPIC_STATE => {
                        let s: StateMsg = serde_json::from_slice(&data).map_err(what)?;
                        let snap = decode_state(path, &s)?;
                        decoded +=
                            (s.node.len() + s.hb.len() + snap.node.len() + snap.hb.len()) as u64;
                        if decoded >= checked + (64 << 20) {
                            fits(decoded)?;
                            checked = decoded;
                        }
                        states.push((s, snap));
                    }
                    TOPIC_METRICS => metrics.push(serde_json::from_slice(&data).map_err(what)?),
                    TOPIC_EVENTS => events.push(serde_json::from_slice(&data).map_err(what)?),
                    _ => {}
                }
            }
            Record::Footer(_) => saw_footer = true,
            _ => {}
        }
    }
    if let Some(what) = missing_end(len, &tail, saw_footer)
        && truncated.is_none()
    {
        let msg = format!(
            "the file ends without {what} after {n_msg} complete messages (the recording was cut short)"
        );
        if !allow_truncated {
            return Err(GmlgError::recording(path, RecordingProblem::Truncated(msg)));
        }
        truncated = Some(msg);
    }
    let meta = meta.ok_or_else(|| {
        bad(
            path,
            format!(
                "an MCAP file, but not a gmlg recording (no `{METADATA_NAME}` metadata record; topics: {})",
                if topics.is_empty() {
                    "none".to_string()
                } else {
                    topics.keys().cloned().collect::<Vec<_>>().join(", ")
                }
            ),
        )
    })?;
    if let Some(t) = &truncated
        && states.is_empty()
    {
        return Err(bad(
            path,
            format!("{t}, before its first complete state frame: nothing to replay"),
        ));
    }
    for (s, _) in &states {
        if (s.width, s.height) != (meta.width, meta.height) {
            return Err(bad(
                path,
                format!(
                    "state at update {} is {}×{} but the recording is {}×{}",
                    s.update, s.width, s.height, meta.width, meta.height
                ),
            ));
        }
    }
    Ok(Recording {
        meta,
        states,
        metrics,
        events,
        topics,
        file_bytes: len,
        truncated,
    })
}

/// Open a recording: the file, its length and its last 8 bytes; refused unless it is a file
/// that starts with the MCAP magic bytes.
fn open(path: &Path) -> Result<(std::fs::File, u64, Vec<u8>), GmlgError> {
    let io = |e| GmlgError::io(format!("reading {}", path.display()), e);
    if !path.exists() {
        return Err(GmlgError::input(path, "no such file"));
    }
    if path.is_dir() {
        return Err(GmlgError::input(path, "a directory, not a recording"));
    }
    let mut file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let (head, tail) = ends(&mut file, len).map_err(io)?;
    if head != mcap::MAGIC {
        return Err(bad(
            path,
            "not an MCAP file (it does not start with the MCAP magic bytes)",
        ));
    }
    Ok((file, len, tail))
}

/// The gmlg metadata record's content, checked (magic, schema version, every field).
fn meta_of(path: &Path, m: &mcap::records::Metadata) -> Result<Meta, GmlgError> {
    let j = m
        .metadata
        .get("json")
        .ok_or_else(|| bad(path, "the gmlg metadata record has no `json` entry"))?;
    let mt: Meta =
        serde_json::from_str(j).map_err(|e| bad(path, format!("the gmlg metadata record: {e}")))?;
    if mt.magic != MAGIC {
        return Err(bad(
            path,
            format!("metadata magic {:?} is not {MAGIC:?}", mt.magic),
        ));
    }
    if mt.schema_version > SCHEMA_VERSION {
        return Err(bad(
            path,
            format!(
                "recorded with schema version {} by gmlg {}; this gmlg {} reads versions up to {SCHEMA_VERSION}: update gmlg",
                mt.schema_version,
                mt.gmlg_version,
                crate::VERSION
            ),
        ));
    }
    mt.validate()
        .map_err(|why| bad(path, format!("the gmlg metadata record: {why}")))?;
    Ok(mt)
}

/// Largest record (or decompressed chunk) accepted: a damaged length field must give an
/// error, not an attempt to allocate it.
const RECORD_LIMIT: usize = 256 << 20;

/// Every record of an MCAP file, chunks unpacked, lengths bounded by [`RECORD_LIMIT`].
///
/// Chunks are decompressed here, not by the `mcap` crate: its streaming decompressor loops
/// forever on a chunk whose compressed size was damaged (seen with one flipped byte).
struct Records<R> {
    src: R,
    reader: mcap::sans_io::LinearReader,
    inner: std::collections::VecDeque<mcap::records::Record<'static>>,
    failed: bool,
}

impl<R: std::io::Read> Records<R> {
    fn new(src: R) -> Records<R> {
        Records {
            src,
            reader: mcap::sans_io::LinearReader::new_with_options(
                mcap::sans_io::LinearReaderOptions::default()
                    .with_skip_end_magic(true)
                    .with_emit_chunks(true)
                    .with_record_length_limit(RECORD_LIMIT),
            ),
            inner: Default::default(),
            failed: false,
        }
    }

    /// The records of one chunk, decompressed with a bounded output and checked by CRC.
    fn unpack(
        header: &mcap::records::ChunkHeader,
        data: &[u8],
    ) -> Result<Vec<mcap::records::Record<'static>>, String> {
        let n = usize::try_from(header.uncompressed_size)
            .ok()
            .filter(|&n| n <= RECORD_LIMIT)
            .ok_or_else(|| {
                format!(
                    "a chunk claims {} bytes uncompressed",
                    header.uncompressed_size
                )
            })?;
        let raw = match header.compression.as_str() {
            "" => data.to_vec(),
            "zstd" => zstd::bulk::decompress(data, n)
                .map_err(|e| format!("a zstd chunk does not decompress: {e}"))?,
            other => return Err(format!("chunk compression `{other}` is not supported")),
        };
        if raw.len() != n {
            return Err(format!(
                "a chunk decompressed to {} bytes instead of {n}",
                raw.len()
            ));
        }
        if header.uncompressed_crc != 0 && crc32fast::hash(&raw) != header.uncompressed_crc {
            return Err("a chunk fails its CRC check".into());
        }
        mcap::read::LinearReader::sans_magic(&raw)
            .map(|r| r.map(|r| r.into_owned()).map_err(|e| e.to_string()))
            .collect()
    }
}

impl<R: std::io::Read> Iterator for Records<R> {
    type Item = Result<mcap::records::Record<'static>, String>;
    fn next(&mut self) -> Option<Self::Item> {
        use mcap::sans_io::LinearReadEvent;
        if let Some(r) = self.inner.pop_front() {
            return Some(Ok(r));
        }
        if self.failed {
            return None;
        }
        while let Some(event) = self.reader.next_event() {
            match event {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    // A read of 0 bytes is the end of the file: the reader then reports the
                    // record it was in as cut short, or ends.
                    let n = loop {
                        match self.src.read(self.reader.insert(need)) {
                            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                            r => break r,
                        }
                    };
                    match n {
                        Ok(n) => self.reader.notify_read(n),
                        Err(e) => {
                            self.failed = true;
                            return Some(Err(format!("reading: {e}")));
                        }
                    }
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    let rec = match mcap::parse_record(opcode, data) {
                        Ok(r) => r.into_owned(),
                        Err(e) => {
                            self.failed = true;
                            return Some(Err(e.to_string()));
                        }
                    };
                    if let mcap::records::Record::Chunk { header, data } = &rec {
                        match Self::unpack(header, data) {
                            Ok(v) => {
                                self.inner.extend(v);
                                if let Some(r) = self.inner.pop_front() {
                                    return Some(Ok(r));
                                }
                                continue;
                            }
                            Err(e) => {
                                self.failed = true;
                                return Some(Err(e));
                            }
                        }
                    }
                    return Some(Ok(rec));
                }
                Err(e) => {
                    self.failed = true;
                    return Some(Err(e.to_string()));
                }
            }
        }
        None
    }
}

/// Decode a state message and check its bytes against its own hash.
fn decode_state(path: &Path, s: &StateMsg) -> Result<Snapshot, GmlgError> {
    if s.schema_version > SCHEMA_VERSION {
        return Err(bad(
            path,
            format!(
                "state at update {} has schema version {} (this gmlg reads up to {SCHEMA_VERSION})",
                s.update, s.schema_version
            ),
        ));
    }
    let b = base64::engine::general_purpose::STANDARD;
    let dec = |name: &str, t: &str| {
        b.decode(t).map_err(|e| {
            bad(
                path,
                format!(
                    "state at update {}: {name} bytes are not base64: {e}",
                    s.update
                ),
            )
        })
    };
    let snap = Snapshot {
        width: s.width,
        height: s.height,
        periodic: s.periodic,
        update: s.update,
        outflow: s.outflow,
        outflow_potential: s.outflow_potential,
        node: dec("node", &s.node)?,
        hb: dec("half-bond", &s.hb)?,
    };
    let n = s.width.checked_mul(s.height);
    if n != Some(snap.node.len()) || n != Some(snap.hb.len()) {
        return Err(bad(
            path,
            format!(
                "state at update {}: {}×{} needs {} bytes per layer, got {} and {}",
                s.update,
                s.width,
                s.height,
                s.width.saturating_mul(s.height),
                snap.node.len(),
                snap.hb.len()
            ),
        ));
    }
    let h = format!("{:016x}", snap.hash());
    if h != s.hash {
        return Err(bad(
            path,
            format!(
                "state at update {}: its bytes hash to {h} but the recording says {} (the file is corrupted)",
                s.update, s.hash
            ),
        ));
    }
    Ok(snap)
}

impl Recording {
    /// Grains with at least one recorded message, in order.
    pub fn grains(&self) -> Vec<u64> {
        let mut g: Vec<u64> = self
            .states
            .iter()
            .filter_map(|(s, _)| s.grain)
            .chain(self.metrics.iter().filter_map(|m| m.grain))
            .collect();
        g.sort_unstable();
        g.dedup();
        g
    }

    /// Whether some recorded updates have metrics but no state frame (replay re-simulates).
    pub fn keyframes_only(&self) -> bool {
        self.metrics.len() > self.states.len()
    }

    /// A human summary (`gmlg replay --info`).
    pub fn summary(&self) -> String {
        let m = &self.meta;
        let mut s = String::new();
        use std::fmt::Write as _;
        let _ = writeln!(
            s,
            "gmlg recording, schema version {}, made by gmlg {} ({}), random-number scheme {}",
            m.schema_version, m.gmlg_version, m.generator, m.random_scheme
        );
        let _ = writeln!(
            s,
            "experiment {}: {}×{} {} lattice, seed {}, p_k={} p_mu={} p_g={}, rules {}{}",
            m.experiment,
            m.width,
            m.height,
            if m.periodic { "periodic" } else { "bounded" },
            m.seed,
            m.params.p_k,
            m.params.p_mu,
            m.params.p_g,
            m.rules_hash,
            m.rules_dir
                .as_ref()
                .map(|d| format!(" (from {d})"))
                .unwrap_or_else(|| " (built in)".into())
        );
        let sel = &m.selection;
        let _ = writeln!(
            s,
            "selection: grains {}, minimum lifetime {}, a state frame every {} update(s)",
            sel.grains
                .map(|(a, b)| if b == u64::MAX {
                    format!("{a}..")
                } else {
                    format!("{a}..{b}")
                })
                .unwrap_or_else(|| "all".into()),
            sel.min_lifetime
                .map(|t| t.to_string())
                .unwrap_or_else(|| "none".into()),
            sel.every
        );
        let _ = writeln!(
            s,
            "file: {} bytes; messages per topic: {}",
            self.file_bytes,
            self.topics
                .iter()
                .map(|(t, n)| format!("{t} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        let (u0, u1) = (
            self.metrics
                .iter()
                .map(|x| x.update)
                .chain(self.states.iter().map(|x| x.1.update))
                .min(),
            self.metrics
                .iter()
                .map(|x| x.update)
                .chain(self.states.iter().map(|x| x.1.update))
                .max(),
        );
        if let (Some(a), Some(b)) = (u0, u1) {
            let _ = writeln!(
                s,
                "updates {a}..={b}: {} state frames ({} key), {} metrics{}",
                self.states.len(),
                self.states.iter().filter(|x| x.0.key).count(),
                self.metrics.len(),
                if self.keyframes_only() {
                    " — key frames only in places: replay re-simulates the rest"
                } else {
                    ""
                }
            );
        } else {
            let _ = writeln!(s, "no frames or metrics recorded");
        }
        let grains = self.grains();
        if !grains.is_empty() {
            let list: Vec<String> = grains.iter().take(12).map(|g| g.to_string()).collect();
            let _ = writeln!(
                s,
                "grains recorded: {}: {}",
                grains.len(),
                list.join(", ") + if grains.len() > 12 { ", …" } else { "" }
            );
        }
        let ends: Vec<&Event> = self
            .events
            .iter()
            .filter(|e| matches!(e, Event::AvalancheEnded { .. }))
            .collect();
        for e in ends.iter().take(12) {
            let _ = writeln!(s, "  {}", e.text());
        }
        if ends.len() > 12 {
            let _ = writeln!(s, "  … {} more avalanches", ends.len() - 12);
        }
        if let Some(t) = &self.truncated {
            let _ = writeln!(s, "warning: {t}");
        }
        s
    }
}
