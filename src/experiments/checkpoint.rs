//! `checkpoint.json`: a half-pile run's state at a grain boundary (lattice, counters, the
//! driver's state, the bytes of `grains.csv` it covers, and the support values of a rule set
//! with memory), its one writer ([`Pile::checkpoint`], [`write_checkpoint`]) and reader
//! ([`read_checkpoint`], [`Pile::restore`]).
//!
//! Integrity: the file ends in a `checksum` (FNV-1a 64 of the text before it), so an edited or
//! damaged file is refused; it holds the state hash of the lattice it describes (checked after
//! restoring, so a corrupted state is refused) and the hash of the `grains.csv` prefix it covers
//! (checked by the driver before it appends, with the row count against the driver's state).

use super::pile::{Pile, PileConfig};
use crate::engine::step::{remembered_support, restore_support};
use crate::engine::{Params, Rules};
use crate::error::GmlgError;
use crate::ruleset::tables::MEMORY_OFF;
use std::path::Path;

/// File name of the checkpoint in a run directory.
pub const CHECKPOINT: &str = "checkpoint.json";

/// A checkpoint of a pile run: enough to continue exactly (random variables are functions of
/// seed, update and site, so the state and counters are all there is).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Checkpoint {
    pub magic: String,
    pub version: String,
    /// The random-number scheme the run drew with (`engine::rng::RANDOM_SCHEME`); a
    /// checkpoint that names none is of scheme 1.
    #[serde(default = "crate::engine::rng::scheme_one")]
    pub random_scheme: u32,
    pub rules_hash: String,
    pub cfg: PileConfig,
    pub params: Params,
    pub grains: u64,
    pub capped: u64,
    pub update: u64,
    pub outflow: u64,
    pub outflow_potential: u64,
    /// Grains of the warm-up still to run (None once measuring), and warm-up state.
    pub driver: serde_json::Value,
    /// Bytes of grains.csv covered by this checkpoint.
    pub csv_bytes: u64,
    /// FNV-1a 64 of those bytes, 16 hex digits.
    pub csv_hash: String,
    /// [`crate::World::state_hash`] of the lattice below, 16 hex digits.
    pub state_hash: String,
    pub node_hex: String,
    pub hb_hex: String,
    /// The support values of a rule set with support `memory` (they are part of the state
    /// then: a node keeps its drawn outcome); absent otherwise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub support_hex: Option<String>,
    /// With `memory contacts`: each node's random number (8 bytes little-endian per node).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub support_draws_hex: Option<String>,
}

fn hex(b: &[u8]) -> String {
    let mut s = String::with_capacity(b.len() * 2);
    for x in b {
        s.push_str(&format!("{x:02x}"));
    }
    s
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

impl Pile {
    /// The checkpoint of this pile, with the driver's state and the `grains.csv` prefix it
    /// covers (`csv_bytes` bytes hashing to `csv_hash`).
    pub fn checkpoint(
        &self,
        rules: &Rules,
        driver: serde_json::Value,
        csv_bytes: u64,
        csv_hash: u64,
    ) -> Checkpoint {
        let remembered = (rules.support_memory() != MEMORY_OFF)
            .then(|| remembered_support(&self.world))
            .flatten();
        Checkpoint {
            magic: "gmlg-pile-checkpoint".into(),
            version: crate::VERSION.into(),
            random_scheme: crate::engine::rng::RANDOM_SCHEME,
            rules_hash: format!("{:016x}", rules.set.rules_hash()),
            cfg: self.cfg.clone(),
            params: rules.params,
            grains: self.grains,
            capped: self.capped,
            update: self.world.update,
            outflow: self.world.outflow,
            outflow_potential: self.world.outflow_potential,
            driver,
            csv_bytes,
            csv_hash: format!("{csv_hash:016x}"),
            state_hash: format!("{:016x}", self.world.state_hash()),
            node_hex: hex(&self.world.node),
            hb_hex: hex(&self.world.hb),
            support_hex: remembered.map(|(b, _)| hex(b)),
            support_draws_hex: remembered.and_then(|(_, d)| {
                d.map(|d| hex(&d.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>()))
            }),
        }
    }

    pub fn restore(c: &Checkpoint) -> Result<Pile, GmlgError> {
        if c.magic != "gmlg-pile-checkpoint" {
            return Err(GmlgError::state("not a gmlg pile checkpoint"));
        }
        let mut p = Pile::new(c.cfg.clone())?;
        let node =
            unhex(&c.node_hex).ok_or_else(|| GmlgError::state("checkpoint state is corrupt"))?;
        let hb = unhex(&c.hb_hex).ok_or_else(|| GmlgError::state("checkpoint state is corrupt"))?;
        if node.len() != p.world.node.len() || hb.len() != p.world.hb.len() {
            return Err(GmlgError::state("checkpoint state has the wrong size"));
        }
        p.world.node = node;
        p.world.hb = hb;
        p.world.update = c.update;
        p.world.invalidate();
        p.world.outflow = c.outflow;
        p.world.outflow_potential = c.outflow_potential;
        if let Some(sh) = &c.support_hex {
            let bulk = unhex(sh)
                .ok_or_else(|| GmlgError::state("checkpoint support values are corrupt"))?;
            let draws = match &c.support_draws_hex {
                None => None,
                Some(h) => Some(
                    unhex(h)
                        .filter(|b| b.len().is_multiple_of(8))
                        .ok_or_else(|| GmlgError::state("checkpoint support draws are corrupt"))?
                        .chunks(8)
                        .map(|c| u64::from_le_bytes(c.try_into().expect("8 bytes")))
                        .collect(),
                ),
            };
            restore_support(&mut p.world, bulk, draws)?;
        }
        p.grains = c.grains;
        p.capped = c.capped;
        let h = format!("{:016x}", p.world.state_hash());
        if h != c.state_hash {
            return Err(GmlgError::state(format!(
                "the checkpoint's lattice hashes to {h}, not to its recorded {}: the state is damaged; start the run again",
                c.state_hash
            )));
        }
        Ok(p)
    }
}

/// The end of a checkpoint file: `,"checksum":"` 16 hex digits `"}`.
const SUM_KEY: &str = ",\"checksum\":\"";
const SUM_TAIL: usize = SUM_KEY.len() + 16 + 2;

/// Write `c` to `path` atomically, sealed with its checksum.
pub fn write_checkpoint(path: &Path, c: &Checkpoint) -> Result<(), GmlgError> {
    let body = serde_json::to_string(c).expect("a checkpoint serializes");
    let sum = crate::ruleset::tables::fnv1a(body.as_bytes());
    let text = format!("{}{SUM_KEY}{sum:016x}\"}}", &body[..body.len() - 1]);
    crate::io::write_atomic(path, text.as_bytes())
}

/// The checkpoint left in an interrupted run directory `dir`.
pub fn read_checkpoint(dir: &Path) -> Result<Checkpoint, GmlgError> {
    let p = dir.join(CHECKPOINT);
    if !p.is_file() {
        return Err(GmlgError::input(
            dir,
            "no checkpoint.json: not an interrupted pile run directory",
        ));
    }
    let text = crate::io::read_text(&p)?;
    let text = text.trim_end();
    let damaged = |why: &str| {
        GmlgError::checkpoint(
            &p,
            format!("{why}: it cannot be trusted to continue the run exactly; start the run again"),
        )
    };
    let cut = text.len().checked_sub(SUM_TAIL).filter(|&i| {
        text.is_char_boundary(i) && text[i..].starts_with(SUM_KEY) && text.ends_with("\"}")
    });
    let Some(i) = cut else {
        return Err(damaged(
            "has no checksum at its end (cut short, edited, or written by an older gmlg)",
        ));
    };
    let body = format!("{}}}", &text[..i]);
    let want = &text[i + SUM_KEY.len()..text.len() - 2];
    let got = format!("{:016x}", crate::ruleset::tables::fnv1a(body.as_bytes()));
    if got != want {
        return Err(damaged(&format!(
            "its content hashes to {got}, not to its checksum {want} (damaged or edited)"
        )));
    }
    let c: Checkpoint =
        serde_json::from_str(&body).map_err(|e| GmlgError::format(&p, e.line(), e.to_string()))?;
    // Settings no run could have had: said as the checkpoint's, not as flags never given.
    c.cfg
        .validate()
        .and_then(|()| c.params.validate())
        .map_err(|e| damaged(&format!("holds settings no run could have ({e})")))?;
    Ok(c)
}
