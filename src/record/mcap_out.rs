//! The MCAP sink: zstd-compressed chunks, JSON messages on four channels and a `gmlg`
//! metadata record written first (so a file cut short still says what made it).
//!
//! | topic | schema | content |
//! |---|---|---|
//! | `/lattice/image` | `foxglove.RawImage` | the lattice drawn as in `--png` (rgb8, base64) |
//! | `/gmlg/state` | `gmlg.State` | node and half-bond bytes (base64), dimensions, counters, hash |
//! | `/gmlg/metrics` | `gmlg.Metrics` | per update: mass, movers, energies, outflow, hash |
//! | `/gmlg/events` | `gmlg.Event` | grain injected, avalanche ended (T, M, dissipated energy) |
//!
//! Log time is the update number in milliseconds (1 update = 1 ms), so Foxglove's timeline
//! scrubs updates.

use super::render::{RenderOptions, render_state};
use super::{Event, Frame, Meta, Metrics, SCHEMA_VERSION, Sink};
use crate::error::GmlgError;
use base64::Engine as _;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

pub const TOPIC_IMAGE: &str = "/lattice/image";
pub const TOPIC_STATE: &str = "/gmlg/state";
pub const TOPIC_METRICS: &str = "/gmlg/metrics";
pub const TOPIC_EVENTS: &str = "/gmlg/events";
/// Name of the metadata record; its `json` key holds the whole [`Meta`].
pub const METADATA_NAME: &str = "gmlg";

/// Nanoseconds of log time per update.
pub const NS_PER_UPDATE: u64 = 1_000_000;

pub const RAW_IMAGE_SCHEMA: &str = r#"{
  "title": "foxglove.RawImage",
  "description": "A raw image",
  "type": "object",
  "properties": {
    "timestamp": {"type": "object", "title": "time", "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}},
    "frame_id": {"type": "string"},
    "width": {"type": "integer", "minimum": 0},
    "height": {"type": "integer", "minimum": 0},
    "encoding": {"type": "string"},
    "step": {"type": "integer", "minimum": 0},
    "data": {"type": "string", "contentEncoding": "base64"}
  }
}"#;

pub const STATE_SCHEMA: &str = r#"{
  "title": "gmlg.State",
  "description": "The exact lattice state before an update: node byte (movers bits 0-5, centre rest bit 6, fluidized flag bit 7) and half-bond byte (rests bits 0-5, solid bit 6, sink bit 7) of every node, column-major (node (i, j) at i*height + j)",
  "type": "object",
  "properties": {
    "schema_version": {"type": "integer"},
    "update": {"type": "integer"},
    "grain": {"type": ["integer", "null"]},
    "key": {"type": "boolean", "description": "first frame of a recorded stretch"},
    "width": {"type": "integer"},
    "height": {"type": "integer"},
    "periodic": {"type": "boolean"},
    "outflow": {"type": "integer"},
    "outflow_potential": {"type": "integer"},
    "node": {"type": "string", "contentEncoding": "base64"},
    "hb": {"type": "string", "contentEncoding": "base64"},
    "hash": {"type": "string", "description": "state hash, 16 hex digits"}
  },
  "required": ["schema_version", "update", "width", "height", "node", "hb", "hash"]
}"#;

pub const METRICS_SCHEMA: &str = r#"{
  "title": "gmlg.Metrics",
  "description": "Measurements after one update",
  "type": "object",
  "properties": {
    "update": {"type": "integer"}, "grain": {"type": ["integer", "null"]},
    "mass": {"type": "integer"}, "movers": {"type": "integer"}, "kinetic": {"type": "integer"},
    "potential": {"type": "integer"}, "fluidized": {"type": "integer"}, "loose": {"type": "integer"},
    "outflow_step": {"type": "integer"}, "outflow": {"type": "integer"},
    "hash": {"type": "string", "description": "state hash after the update, 16 hex digits"}
  }
}"#;

pub const EVENT_SCHEMA: &str = r#"{
  "title": "gmlg.Event",
  "description": "grain_injected {update, grain, i, j, node, hb} or avalanche_ended {update, grain, lifetime, outflow, dissipated, mass, capped}",
  "type": "object",
  "properties": {"kind": {"type": "string", "enum": ["grain_injected", "avalanche_ended"]}},
  "required": ["kind"]
}"#;

/// The JSON body of a `/gmlg/state` message.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct StateMsg {
    pub schema_version: u32,
    pub update: u64,
    pub grain: Option<u64>,
    #[serde(default)]
    pub key: bool,
    pub width: usize,
    pub height: usize,
    #[serde(default)]
    pub periodic: bool,
    #[serde(default)]
    pub outflow: u64,
    #[serde(default)]
    pub outflow_potential: u64,
    pub node: String,
    pub hb: String,
    pub hash: String,
}

impl StateMsg {
    pub fn of(f: &Frame) -> StateMsg {
        let b = base64::engine::general_purpose::STANDARD;
        StateMsg {
            schema_version: SCHEMA_VERSION,
            update: f.snap.update,
            grain: f.grain,
            key: f.key,
            width: f.snap.width,
            height: f.snap.height,
            periodic: f.snap.periodic,
            outflow: f.snap.outflow,
            outflow_potential: f.snap.outflow_potential,
            node: b.encode(&f.snap.node),
            hb: b.encode(&f.snap.hb),
            hash: format!("{:016x}", f.snap.hash()),
        }
    }
}

/// Writes a recording to an MCAP file.
pub struct McapSink {
    path: PathBuf,
    writer: Option<mcap::Writer<BufWriter<std::fs::File>>>,
    every: u64,
    image: RenderOptions,
    ch: [u16; 4],
    seq: u32,
    counts: [u64; 4],
}

fn err(path: &Path, e: impl std::fmt::Display) -> GmlgError {
    GmlgError::io(
        format!("writing {}", path.display()),
        std::io::Error::other(e.to_string()),
    )
}

impl McapSink {
    /// Create `path` and write the header, schemas, channels and the metadata record.
    /// `every`: a frame every this many updates; `image`: how `/lattice/image` is drawn.
    pub fn create(
        path: &Path,
        meta: &Meta,
        every: u64,
        image: RenderOptions,
    ) -> Result<McapSink, GmlgError> {
        let f = std::fs::File::create(path)
            .map_err(|e| GmlgError::io(format!("creating {}", path.display()), e))?;
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!("gmlg {}", crate::VERSION))
            // Small chunks: a run killed without warning loses at most one chunk.
            .chunk_size(Some(256 * 1024))
            .create(BufWriter::new(f))
            .map_err(|e| err(path, e))?;
        let mut md = BTreeMap::new();
        md.insert(
            "json".to_string(),
            serde_json::to_string(meta).expect("meta serializes"),
        );
        md.insert("schema_version".into(), meta.schema_version.to_string());
        md.insert("gmlg_version".into(), meta.gmlg_version.clone());
        md.insert("random_scheme".into(), meta.random_scheme.to_string());
        md.insert("experiment".into(), meta.experiment.clone());
        md.insert("rules_hash".into(), meta.rules_hash.clone());
        md.insert("seed".into(), meta.seed.to_string());
        md.insert(
            "params".into(),
            format!(
                "p_k={} p_mu={} p_g={}",
                meta.params.p_k, meta.params.p_mu, meta.params.p_g
            ),
        );
        w.write_metadata(&mcap::records::Metadata {
            name: METADATA_NAME.into(),
            metadata: md,
        })
        .map_err(|e| err(path, e))?;
        let mut ch = [0u16; 4];
        let none = BTreeMap::new();
        for (slot, (topic, name, schema)) in [
            (TOPIC_IMAGE, "foxglove.RawImage", RAW_IMAGE_SCHEMA),
            (TOPIC_STATE, "gmlg.State", STATE_SCHEMA),
            (TOPIC_METRICS, "gmlg.Metrics", METRICS_SCHEMA),
            (TOPIC_EVENTS, "gmlg.Event", EVENT_SCHEMA),
        ]
        .into_iter()
        .enumerate()
        {
            let sid = w
                .add_schema(name, "jsonschema", schema.as_bytes())
                .map_err(|e| err(path, e))?;
            ch[slot] = w
                .add_channel(sid, topic, "json", &none)
                .map_err(|e| err(path, e))?;
        }
        Ok(McapSink {
            path: path.to_path_buf(),
            writer: Some(w),
            every: every.max(1),
            image,
            ch,
            seq: 0,
            counts: [0; 4],
        })
    }

    fn write(&mut self, slot: usize, update: u64, body: &[u8]) -> Result<(), GmlgError> {
        let w = self
            .writer
            .as_mut()
            .ok_or_else(|| err(&self.path, "the recording is already closed"))?;
        let t = update.saturating_mul(NS_PER_UPDATE);
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: self.ch[slot],
                sequence: self.seq,
                log_time: t,
                publish_time: t,
            },
            body,
        )
        .map_err(|e| err(&self.path, e))?;
        self.seq = self.seq.wrapping_add(1);
        self.counts[slot] += 1;
        Ok(())
    }
}

impl Sink for McapSink {
    fn every(&self) -> u64 {
        self.every
    }

    fn frame(&mut self, f: &Frame) -> Result<(), GmlgError> {
        let s = &f.snap;
        let img = render_state(s.width, s.height, &s.node, &s.hb, &self.image);
        let t = s.update.saturating_mul(NS_PER_UPDATE);
        let b = base64::engine::general_purpose::STANDARD;
        let raw = serde_json::json!({
            "timestamp": {"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000},
            "frame_id": "lattice",
            "width": img.width,
            "height": img.height,
            "encoding": "rgb8",
            "step": img.width * 3,
            "data": b.encode(&img.rgb),
        });
        self.write(0, s.update, raw.to_string().as_bytes())?;
        let st = serde_json::to_vec(&StateMsg::of(f)).expect("state serializes");
        self.write(1, s.update, &st)
    }

    fn metrics(&mut self, m: &Metrics) -> Result<(), GmlgError> {
        let body = serde_json::to_vec(m).expect("metrics serialize");
        self.write(2, m.update, &body)
    }

    fn event(&mut self, e: &Event) -> Result<(), GmlgError> {
        let body = serde_json::to_vec(e).expect("event serializes");
        self.write(3, e.update(), &body)
    }

    fn finish(&mut self) -> Result<String, GmlgError> {
        if let Some(mut w) = self.writer.take() {
            w.finish().map_err(|e| err(&self.path, e))?;
            let mut inner = w.into_inner();
            use std::io::Write as _;
            inner
                .flush()
                .and_then(|()| inner.get_ref().sync_all())
                .map_err(|e| err(&self.path, e))?;
        }
        let size = std::fs::metadata(&self.path).map(|m| m.len()).unwrap_or(0);
        Ok(format!(
            "{}: {} frames (image + state), {} metrics, {} events, {}",
            self.path.display(),
            self.counts[1],
            self.counts[2],
            self.counts[3],
            human_bytes(size)
        ))
    }
}

/// `1.2 MB`-style sizes.
pub fn human_bytes(n: u64) -> String {
    if n < 10_000 {
        format!("{n} B")
    } else if n < 10_000_000 {
        format!("{:.1} kB", n as f64 / 1e3)
    } else {
        format!("{:.1} MB", n as f64 / 1e6)
    }
}
