//! Reading our MCAP recordings back, and exact replay: re-simulating between key frames from
//! the recorded seed and rules, checked against every recorded state hash.

use super::mcap_out::{METADATA_NAME, StateMsg, TOPIC_EVENTS, TOPIC_METRICS, TOPIC_STATE};
use super::{Event, Frame, MAGIC, Meta, Metrics, SCHEMA_VERSION, Sink, Snapshot};
use crate::engine::rules::Rules;
use crate::error::GmlgError;
use crate::ruleset::lattice::NodeState;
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

fn bad(path: &Path, msg: impl std::fmt::Display) -> GmlgError {
    GmlgError::Recording {
        path: path.display().to_string(),
        msg: msg.to_string(),
    }
}

/// Read and validate a recording. A file cut short (a run killed without warning) is an
/// error unless `allow_truncated`, which keeps every complete record before the cut.
pub fn read(path: &Path, allow_truncated: bool) -> Result<Recording, GmlgError> {
    let bytes = std::fs::read(path).map_err(|e| GmlgError::Io {
        context: format!("reading {}", path.display()),
        source: e,
    })?;
    if bytes.len() < 8 || &bytes[..8] != mcap::MAGIC {
        return Err(bad(
            path,
            "not an MCAP file (it does not start with the MCAP magic bytes)",
        ));
    }
    let mut meta: Option<Meta> = None;
    let mut channels: BTreeMap<u16, String> = BTreeMap::new();
    let mut topics: BTreeMap<String, u64> = BTreeMap::new();
    let mut states = Vec::new();
    let mut metrics = Vec::new();
    let mut events = Vec::new();
    let mut truncated = None;
    let mut saw_footer = false;
    let mut n_msg = 0u64;
    for rec in Records::new(&bytes) {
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
                return Err(bad(
                    path,
                    format!(
                        "{msg} (was the run killed? `--allow-truncated` replays what is readable)"
                    ),
                ));
            }
        };
        use mcap::records::Record;
        match rec {
            Record::Metadata(m) if m.name == METADATA_NAME => {
                let j = m
                    .metadata
                    .get("json")
                    .ok_or_else(|| bad(path, "the gmlg metadata record has no `json` entry"))?;
                let mt: Meta = serde_json::from_str(j)
                    .map_err(|e| bad(path, format!("the gmlg metadata record: {e}")))?;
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
                meta = Some(mt);
            }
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
    if !saw_footer && truncated.is_none() {
        let msg = format!(
            "the file ends without an MCAP footer after {n_msg} complete messages (the recording was cut short)"
        );
        if !allow_truncated {
            return Err(bad(
                path,
                format!("{msg}; `--allow-truncated` replays what is readable"),
            ));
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
        file_bytes: bytes.len() as u64,
        truncated,
    })
}

/// Largest record (or decompressed chunk) accepted: a damaged length field must give an
/// error, not an attempt to allocate it.
const RECORD_LIMIT: usize = 256 << 20;

/// Every record of an MCAP file, chunks unpacked, lengths bounded by [`RECORD_LIMIT`].
///
/// Chunks are decompressed here, not by the `mcap` crate: its streaming decompressor loops
/// forever on a chunk whose compressed size was damaged (seen with one flipped byte).
struct Records<'a> {
    buf: &'a [u8],
    reader: mcap::sans_io::LinearReader,
    inner: std::collections::VecDeque<mcap::records::Record<'static>>,
    failed: bool,
}

impl<'a> Records<'a> {
    fn new(buf: &'a [u8]) -> Records<'a> {
        Records {
            buf,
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

impl Iterator for Records<'_> {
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
                    let len = need.min(self.buf.len());
                    self.reader.insert(len).copy_from_slice(&self.buf[..len]);
                    self.reader.notify_read(len);
                    self.buf = &self.buf[len..];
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
            "gmlg recording, schema version {}, made by gmlg {} ({})",
            m.schema_version, m.gmlg_version, m.generator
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

/// How to replay.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Only the stretch of this grain.
    pub grain: Option<u64>,
    /// Re-simulate between key frames and check every recorded hash. Off: the recorded
    /// frames only.
    pub verify: bool,
}

/// What a replay did.
#[derive(Clone, Debug, Default, serde::Serialize)]
pub struct ReplaySummary {
    /// Updates re-simulated.
    pub simulated: u64,
    /// Recorded metrics hashes matched by the re-simulation.
    pub hashes_matched: u64,
    /// Recorded state frames matched byte for byte by the re-simulation.
    pub states_matched: u64,
    /// Frames given to the sinks.
    pub frames_out: u64,
    pub stretches: u64,
}

/// Check that exact replay is possible with these rules and this engine, or say why not.
pub fn check_replayable(rec: &Recording, rules: &Rules) -> Result<(), String> {
    let m = &rec.meta;
    if m.gmlg_version != crate::VERSION {
        return Err(format!(
            "recorded by gmlg {}, this is gmlg {}: exact replay needs the same engine (use --no-verify to render the recorded frames only)",
            m.gmlg_version,
            crate::VERSION
        ));
    }
    let h = format!("{:016x}", rules.set.rules_hash());
    if h != m.rules_hash {
        return Err(format!(
            "recorded with rules {}{}, but the rules given hash to {h}: pass --rules DIR with the recorded rule set (or --no-verify to render the recorded frames only)",
            m.rules_hash,
            m.rules_dir
                .as_ref()
                .map(|d| format!(" (from {d})"))
                .unwrap_or_else(|| " (built in)".into())
        ));
    }
    if rules.support_memory() != crate::ruleset::tables::MEMORY_OFF {
        return Err(
            "the rule set uses support memory (`memory` in support.rules): a node's support outcome is kept from update to update, and recordings do not save it, so the states between key frames cannot be re-simulated exactly (use --no-verify to render the recorded frames only)".into(),
        );
    }
    if rules.params != m.params {
        return Err(format!(
            "recorded with p_k={} p_mu={} p_g={}, the rules given have p_k={} p_mu={} p_g={}",
            m.params.p_k,
            m.params.p_mu,
            m.params.p_g,
            rules.params.p_k,
            rules.params.p_mu,
            rules.params.p_g
        ));
    }
    Ok(())
}

/// Replay a recording into sinks: every recorded update of the selected stretches, with the
/// states between key frames re-simulated (`verify`) and checked against the recorded hashes.
pub fn replay(
    path: &Path,
    rec: &Recording,
    rules: &Rules,
    opts: &ReplayOptions,
    sinks: &mut [Box<dyn Sink>],
    progress: &dyn Fn(u64, u64),
) -> Result<ReplaySummary, GmlgError> {
    if opts.verify {
        check_replayable(rec, rules).map_err(|m| bad(path, m))?;
    }
    let want = |g: Option<u64>| opts.grain.is_none_or(|n| g == Some(n));
    if let Some(n) = opts.grain
        && !rec.grains().contains(&n)
    {
        let g = rec.grains();
        return Err(bad(
            path,
            format!(
                "grain {n} is not in this recording (recorded grains: {})",
                if g.is_empty() {
                    "none".to_string()
                } else {
                    g.iter()
                        .take(20)
                        .map(|x| x.to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                }
            ),
        ));
    }
    let metrics: BTreeMap<u64, &Metrics> = rec.metrics.iter().map(|m| (m.update, m)).collect();
    let mut injections: BTreeMap<u64, Vec<&Event>> = BTreeMap::new();
    for e in &rec.events {
        if matches!(e, Event::GrainInjected { .. }) {
            injections.entry(e.update()).or_default().push(e);
        }
    }
    let states: BTreeMap<u64, &(StateMsg, Snapshot)> =
        rec.states.iter().map(|s| (s.1.update, s)).collect();
    let wants_classes = sinks.iter().any(|s| s.wants_classes());
    let mut sum = ReplaySummary::default();
    let total = rec.metrics.len().max(rec.states.len()) as u64;
    let mut events = rec.events.iter().peekable();
    let emit_frame = |w: &crate::World,
                      grain: Option<u64>,
                      key: bool,
                      sinks: &mut [Box<dyn Sink>],
                      sum: &mut ReplaySummary|
     -> Result<(), GmlgError> {
        let f = Frame::capture(
            w,
            grain,
            key,
            wants_classes.then_some((rules, rec.meta.seed)),
        );
        let mut taken = false;
        for s in sinks.iter_mut() {
            if key || w.update.is_multiple_of(s.every()) {
                s.frame(&f)?;
                taken = true;
            }
        }
        sum.frames_out += taken as u64;
        Ok(())
    };
    // Events are forwarded in update order, as the replay passes them.
    let mut flush_events = |upto: u64, sinks: &mut [Box<dyn Sink>]| -> Result<(), GmlgError> {
        while let Some(e) = events.peek() {
            if e.update() > upto {
                break;
            }
            let e = events.next().expect("peeked");
            if want(e.grain()) {
                for s in sinks.iter_mut() {
                    s.event(e)?;
                }
            }
        }
        Ok(())
    };
    if !opts.verify {
        // The recorded frames only, with the metrics and events between them.
        let mut ms = rec.metrics.iter().peekable();
        for (s, snap) in &rec.states {
            if !want(s.grain) {
                continue;
            }
            while let Some(m) = ms.peek() {
                if m.update > snap.update {
                    break;
                }
                let m = ms.next().expect("peeked");
                if want(m.grain) {
                    for sk in sinks.iter_mut() {
                        sk.metrics(m)?;
                    }
                }
            }
            flush_events(snap.update, sinks)?;
            let w = snap.to_world()?;
            emit_frame(&w, s.grain, s.key, sinks, &mut sum)?;
            sum.stretches += s.key as u64;
            progress(sum.frames_out, total);
        }
        for m in ms.filter(|m| want(m.grain)) {
            for sk in sinks.iter_mut() {
                sk.metrics(m)?;
            }
        }
        flush_events(u64::MAX, sinks)?;
        return Ok(sum);
    }
    let mut done_upto: Option<u64> = None;
    for (s, snap) in &rec.states {
        // Frames inside a stretch already replayed were checked and emitted there.
        if !want(s.grain) || done_upto.is_some_and(|u| snap.update <= u) {
            continue;
        }
        let mut w = snap.to_world()?;
        let mut stepper = crate::engine::Stepper::with_active_region(rec.meta.active_region);
        sum.stretches += 1;
        flush_events(snap.update, sinks)?;
        emit_frame(&w, s.grain, true, sinks, &mut sum)?;
        let mut grain = s.grain;
        loop {
            let u = w.update;
            let Some(m) = metrics.get(&(u + 1)) else {
                break;
            };
            if !want(m.grain) {
                break;
            }
            stepper.step(&mut w, rules, rec.meta.seed);
            sum.simulated += 1;
            let h = format!("{:016x}", w.state_hash());
            if h != m.hash {
                return Err(bad(
                    path,
                    format!(
                        "exact replay diverged at update {}: the recording says state hash {}, the re-simulation gives {h}",
                        u + 1,
                        m.hash
                    ),
                ));
            }
            sum.hashes_matched += 1;
            for sk in sinks.iter_mut() {
                sk.metrics(m)?;
            }
            if let Some((ns, _)) = states.get(&(u + 1))
                && ns.key
                && !want(ns.grain)
            {
                // The next grain is not wanted: end on this grain's final state, before the
                // next injection.
                emit_frame(&w, grain, false, sinks, &mut sum)?;
                break;
            }
            for e in injections.get(&(u + 1)).into_iter().flatten() {
                if let Event::GrainInjected {
                    i,
                    j,
                    node,
                    hb,
                    grain: g,
                    ..
                } = e
                {
                    if *i >= w.width || *j >= w.height || !w.is_fluid(*i, *j) {
                        return Err(bad(
                            path,
                            format!(
                                "injection at update {} on node ({i}, {j}) is outside the fluid lattice",
                                u + 1
                            ),
                        ));
                    }
                    w.set_state(*i, *j, NodeState::new(*node, *hb));
                    grain = *g;
                }
            }
            flush_events(u + 1, sinks)?;
            if let Some((ns, nsnap)) = states.get(&(u + 1)) {
                if nsnap.node != w.node || nsnap.hb != w.hb || nsnap.outflow != w.outflow {
                    return Err(bad(
                        path,
                        format!(
                            "exact replay diverged at update {}: the recorded state frame differs from the re-simulated one",
                            u + 1
                        ),
                    ));
                }
                sum.states_matched += 1;
                grain = ns.grain;
            }
            emit_frame(&w, grain, false, sinks, &mut sum)?;
            progress(sum.frames_out, total);
        }
        done_upto = Some(w.update);
        progress(sum.frames_out, total);
    }
    flush_events(u64::MAX, sinks)?;
    Ok(sum)
}
