//! The rule-set compiler: parser, symmetry expander and validator of the `.rules` files.
//!
//! This module depends on `std` only and is compiled twice: into `build.rs` (which turns
//! `rules/` into static tables) and into the library (which audits rule sets and loads
//! edited ones at run time). Both therefore produce the same tables from the same files.
//!
//! The flow: `parse` reads a file into its syntax tree, `expand` expands it under its
//! symmetries, validates it and encodes it (`tables` is the encoding, `lattice` and `poly`
//! the quantities and exact probabilities both use); `compile` does this for a rule set's five
//! files. `audit` holds the tools that draw, dump, diff and audit a compiled set; `circuit`
//! turns a table into a checked boolean circuit over bit planes.

// Loops over the six directions index several arrays at once; an index reads clearest.
#![allow(clippy::needless_range_loop)]

pub mod audit;
pub mod circuit;
pub mod expand;
pub mod lattice;
pub mod parse;
pub mod poly;
pub mod tables;

pub use expand::describe::describe_outcome;
pub use expand::{ExpandedFamily, Provenance};
pub use parse::{FamilyKind, RuleError, RuleFile};
pub use tables::{FamilyTable, TableSet};

/// Version of the generator, recorded in generated tables and run outputs.
pub const GENERATOR_VERSION: &str = "gmlg-rules/1";

/// File names of a rule set, in family order.
pub const RULE_FILES: [&str; 5] = [
    "collision.rules",
    "friction.rules",
    "gravity.rules",
    "bond.rules",
    "support.rules",
];

/// A compiled rule set with everything the auditing tools need.
pub struct Compiled {
    pub tables: TableSet,
    pub files: Vec<RuleFile>,
    pub expanded: Vec<ExpandedFamily>,
}

/// Compile the five rule files (path used in messages, bytes). Returns every file's first
/// error when any is invalid.
pub fn compile(sources: &[(String, Vec<u8>)]) -> Result<Compiled, Vec<RuleError>> {
    let mut errors = Vec::new();
    let mut files = Vec::new();
    for (i, (path, bytes)) in sources.iter().enumerate() {
        match parse::parse_file(path, bytes) {
            Ok(f) => {
                let want = FamilyKind::ALL[i.min(4)];
                if f.family != want {
                    errors.push(f.err(
                        f.family_loc,
                        format!(
                            "this file declares family '{}' but {} must declare '{}'",
                            f.family.name(),
                            RULE_FILES[i.min(4)],
                            want.name()
                        ),
                    ));
                } else {
                    files.push(f);
                }
            }
            Err(e) => errors.push(e),
        }
    }
    if sources.len() != 5 {
        errors.push(RuleError::new(
            "<rule set>",
            1,
            1,
            format!(
                "a rule set has 5 files ({}), got {}",
                RULE_FILES.join(", "),
                sources.len()
            ),
        ));
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let mut enc = expand::Encoder::new();
    let mut expanded = Vec::new();
    for f in &files {
        match expand::expand_family(f, &mut enc) {
            Ok(x) => expanded.push(x),
            Err(e) => errors.push(e),
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    let support = &files[4];
    let persist = persist_expr(support, &mut enc).map_err(|e| vec![e])?;
    let mut it = expanded.iter().map(|x| x.table.clone());
    let mut next = || it.next().unwrap_or_default();
    let tables = TableSet {
        collision: next(),
        friction: next(),
        gravity: next(),
        bond: next(),
        support: next(),
        exprs: enc.exprs,
        persist,
        memory: support.memory.map_or(tables::MEMORY_OFF, |(m, _)| m),
        hashes: sources
            .iter()
            .zip(RULE_FILES)
            .map(|((_, b), n)| (n.to_string(), tables::fnv1a(b)))
            .collect(),
    };
    Ok(Compiled {
        tables,
        files,
        expanded,
    })
}

/// The expression id of the support family's persistence (0 when it declares none), which
/// must lie in [0, 1] for all parameter values.
fn persist_expr(support: &RuleFile, enc: &mut expand::Encoder) -> Result<u32, RuleError> {
    let Some((p, text, loc)) = &support.persist else {
        return Ok(0);
    };
    let check = |v: &poly::Poly, what: &str| {
        v.check_nonneg().map_err(|pt| {
            support.err(
                *loc,
                format!(
                    "persistence '{text}' {what} at p_k={}, p_mu={}, p_g={}",
                    pt[0], pt[1], pt[2]
                ),
            )
        })
    };
    check(p, "is negative")?;
    let q = poly::Poly::one()
        .sub(p)
        .map_err(|_| support.err(*loc, "expression too large"))?;
    check(&q, "exceeds 1")?;
    Ok(enc.expr(p))
}

/// Read and compile a rule directory.
pub fn compile_dir(dir: &std::path::Path) -> Result<Compiled, Vec<RuleError>> {
    let mut sources = Vec::new();
    let mut errors = Vec::new();
    for name in RULE_FILES {
        let p = dir.join(name);
        let shown = p.display().to_string();
        match std::fs::metadata(&p) {
            Ok(m) if m.len() as usize > parse::MAX_FILE_BYTES => {
                errors.push(RuleError::too_large(shown, m.len()));
                continue;
            }
            _ => {}
        }
        match std::fs::read(&p) {
            Ok(b) => sources.push((shown, b)),
            Err(e) => errors.push(RuleError::new(shown, 1, 1, format!("cannot read: {e}"))),
        }
    }
    if !errors.is_empty() {
        return Err(errors);
    }
    compile(&sources)
}
