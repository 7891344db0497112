//! `checkpoint.json`: a half-pile run's state at a grain boundary (lattice, counters, the
//! driver's state, the bytes of `grains.csv` it covers, and the support values of a rule set
//! with memory), its one writer ([`Pile::checkpoint`]) and reader ([`read_checkpoint`],
//! [`Pile::restore`]).

use super::pile::{Pile, PileConfig};
use crate::engine::step::{remembered_support, restore_support};
use crate::engine::{Params, Rules};
use crate::error::GmlgError;
use crate::ruleset::tables::MEMORY_OFF;
use std::path::Path;

/// File name of the checkpoint in a run directory.
pub const CHECKPOINT: &str = "checkpoint.json";

/// A checkpoint of a pile run: enough to continue exactly (random streams are derived from
/// seed and update counter, so the state and counters are all there is).
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Checkpoint {
    pub magic: String,
    pub version: String,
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
    pub fn checkpoint(
        &self,
        rules: &Rules,
        driver: serde_json::Value,
        csv_bytes: u64,
    ) -> Checkpoint {
        let remembered = (rules.support_memory() != MEMORY_OFF)
            .then(|| remembered_support(&self.world))
            .flatten();
        Checkpoint {
            magic: "gmlg-pile-checkpoint".into(),
            version: crate::VERSION.into(),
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
        Ok(p)
    }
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
    crate::io::read_json(&p)
}
