//! `gmlg rules …`: check, show, dump, diff and audit rule sets.

use super::args::{ParamArgs, RulesArg, rules_dir};
use super::fail::{Failure, usage};
use anyhow::Result;
use clap::Subcommand;
use gmlg::ruleset::audit::*;
use gmlg::ruleset::describe_outcome;
use gmlg::ruleset::lattice::*;
use gmlg::ruleset::{Compiled, FamilyKind, compile_dir};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// A rule family (`--family`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FamilyArg {
    Collision,
    Friction,
    Gravity,
    Bond,
    Support,
}

impl FamilyArg {
    fn kind(self) -> FamilyKind {
        match self {
            FamilyArg::Collision => FamilyKind::Collision,
            FamilyArg::Friction => FamilyKind::Friction,
            FamilyArg::Gravity => FamilyKind::Gravity,
            FamilyArg::Bond => FamilyKind::Bond,
            FamilyArg::Support => FamilyKind::Support,
        }
    }
}

/// The format of `gmlg rules dump`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DumpFormat {
    Csv,
    Markdown,
    Json,
}

#[derive(Subcommand)]
pub enum RulesCmd {
    /// Parse, expand and validate a rule set with the same code build.rs uses; per family the
    /// cases, expanded inputs, inputs left to the default, and the invariants checked.
    Check {
        /// Rule directory (default: the rules/ the built-in tables were expanded from).
        #[arg(long, value_name = "DIR")]
        rules: Option<PathBuf>,
    },
    /// Draw one input and every outcome, with branch, probability, case and rule-file line.
    #[command(
        after_help = "STATE is a number (decimal, 0b…, 0x…: half-bond pattern·128 + node byte) or a notation: \
movers by direction N NE SE S SW NW (c0…c5, clockwise from up), the centre rest particle o, a rest particle on \
half-bond D as rD (rN … rNW), '-' for empty; e.g. \"N S rNE\" is the head-on pair with one scattering direction \
blocked (Fig. 1b). --blocked adds half-bond rests as a 6-bit mask (bit d = direction d).\n\
For the bond family STATE is 'X Y' with sides 0, M, R (Y also W), e.g. \"M R\", plus --bulk-x/--bulk-y; for the \
support family it is 'SE S SW' classes (none solid bulk fbulk perched fperched), e.g. \"solid bulk none\", plus --fluidized."
    )]
    Show {
        state: String,
        /// Half-bond rest particles to add, as a 6-bit mask (decimal, 0b…, 0x…).
        #[arg(long, value_parser = mask6)]
        blocked: Option<u8>,
        /// Family of the input.
        #[arg(long, value_enum, default_value_t = FamilyArg::Collision)]
        family: FamilyArg,
        /// Context value for families that declare one (bits: 1 supported(SE), 2 supported(S),
        /// 4 supported(SW), 8 empty(S)).
        #[arg(long, default_value_t = 0, value_parser = clap::value_parser!(u8).range(0..16))]
        context: u8,
        /// Bond family: X's node is bulk.
        #[arg(long)]
        bulk_x: bool,
        /// Bond family: Y's node is bulk.
        #[arg(long)]
        bulk_y: bool,
        /// Bond family: X's node is perched (bulk on the node below and one lower diagonal;
        /// implies --bulk-x).
        #[arg(long)]
        perched_x: bool,
        /// Bond family: Y's node is perched (implies --bulk-y).
        #[arg(long)]
        perched_y: bool,
        /// Support family: the node was fluidized in the last update.
        #[arg(long)]
        fluidized: bool,
        #[command(flatten)]
        params: ParamArgs,
        #[command(flatten)]
        rules: RulesArg,
    },
    /// Every expanded entry with provenance (case, file:line): one row per (input, outcome).
    Dump {
        /// Output format.
        #[arg(long, value_enum, default_value_t = DumpFormat::Csv)]
        format: DumpFormat,
        /// Rule directory (default: the rules/ the built-in tables were expanded from).
        #[arg(long, value_name = "DIR")]
        rules: Option<PathBuf>,
        /// Only this family.
        #[arg(long, value_enum)]
        family: Option<FamilyArg>,
    },
    /// Every input whose outcomes or probabilities differ between two rule sets.
    Diff { a: PathBuf, b: PathBuf },
    /// Entries where the rule files deviate from the model's principles (maximum mixing and
    /// dissipation, exchange, independent friction, MODEL.md's bond table and support).
    Audit {
        /// Rule directory (default: the rules/ the built-in tables were expanded from).
        #[arg(long, value_name = "DIR")]
        rules: Option<PathBuf>,
    },
    /// Each family's rule circuit (a shared BDD over bit planes, one multiplexer per node, that
    /// maps input bits and the branch and outcome numbers of the random choice to the outcome
    /// bits): its size, word operations, depth, and the check on every care point of the table.
    #[command(
        after_help = "Without --rules: the circuits build.rs synthesized from rules/ (and refused to emit unless they reproduced the tables). With --rules DIR: synthesized and checked now, by the same code. Operations count a multiplexer as 3 word operations (and, and-not, or) on 64 sites at once; 'per site' divides by 64. See ARCHITECTURE.md, 'Rule circuits'."
    )]
    Circuits {
        /// Rule directory (default: the built-in circuits).
        #[arg(long, value_name = "DIR")]
        rules: Option<PathBuf>,
        /// Print JSON (one object per family) instead of the table.
        #[arg(long)]
        json: bool,
    },
}

pub fn default_dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/rules"))
}

/// Compile a rule set; one that does not compile ends the command with exit code 1, every
/// error with its file, line, column and caret.
fn compile(dir: &Path) -> Result<Compiled> {
    compile_dir(dir).map_err(|errs| {
        let mut msg: Vec<String> = errs.iter().map(|e| e.with_caret()).collect();
        msg.push(format!("{}: {} error(s)", dir.display(), errs.len()));
        Failure {
            msg: msg.join("\n"),
            code: 1,
        }
        .into()
    })
}

/// The rule directory of `--rules` (checked to be one) or the default.
fn rules_or_default(rules: Option<PathBuf>) -> Result<PathBuf> {
    match rules {
        Some(d) => {
            rules_dir("--rules ", &d)?;
            Ok(d)
        }
        None => Ok(default_dir()),
    }
}

fn parse_num(t: &str) -> Option<u64> {
    if let Some(b) = t.strip_prefix("0b") {
        u64::from_str_radix(b, 2).ok()
    } else if let Some(x) = t.strip_prefix("0x") {
        u64::from_str_radix(x, 16).ok()
    } else {
        t.parse::<u64>().ok()
    }
}

/// A 6-bit mask (decimal, 0b…, 0x…).
fn mask6(s: &str) -> Result<u8, String> {
    parse_num(s.trim())
        .filter(|m| *m < 64)
        .map(|m| m as u8)
        .ok_or_else(|| "a 6-bit mask (decimal, 0b…, 0x…)".into())
}

/// A node state: a number (half-bond pattern·128 + node byte) or the notation of movers,
/// centre and half-bond rests; a slot named twice is an error (a node holds one particle per
/// slot).
pub fn parse_state(s: &str) -> Result<NodeState, String> {
    let t = s.trim();
    if let Some(n) = parse_num(t) {
        if n >= 8192 {
            return Err(format!(
                "state {n} is out of range (0..8191 = half-bond pattern·128 + node byte)"
            ));
        }
        return Ok(NodeState::from_index(n as usize));
    }
    let mut st = NodeState::new(0, 0);
    for tok in t.split_whitespace() {
        if tok == "-" {
            continue;
        }
        let before = st;
        if tok == "o" {
            st.node |= CENTRE;
        } else if let Some(d) = tok.strip_prefix('r').and_then(dir_from_name) {
            st.hb |= 1 << d;
        } else if let Some(d) = dir_from_name(tok) {
            st.node |= 1 << d;
        } else {
            return Err(format!(
                "unknown token '{tok}' in state (movers N NE SE S SW NW, centre o, rest rN…rNW, '-')"
            ));
        }
        if st == before {
            return Err(format!(
                "'{tok}' is named twice in state '{t}' (a slot holds one particle)"
            ));
        }
    }
    Ok(st)
}

fn draw_outcome(kind: FamilyKind, code: u32) -> Vec<String> {
    if kind.is_node() {
        draw_node(NodeState::decode(code).0)
    } else {
        vec![
            String::new(),
            String::new(),
            describe_outcome(kind, code),
            String::new(),
            String::new(),
        ]
    }
}

fn show_dist(c: &Compiled, kind: FamilyKind, idx: usize, params: [f64; 3]) {
    let fi = family_index(kind);
    let x = &c.expanded[fi];
    let Some(Some(d)) = x.dists.get(idx) else {
        println!(
            "not a valid input of the {} family (exclusion rule or unused index)",
            kind.name()
        );
        return;
    };
    let prov = &x.provenance[idx];
    let from = prov
        .steps
        .iter()
        .map(|(n, l)| format!("case {n} at {}:{l}", c.files[fi].path))
        .collect::<Vec<_>>()
        .join(", then ");
    println!(
        "{} input: {}   ({from})",
        kind.name(),
        describe_input(c, kind, idx)
    );
    if kind.is_node() {
        print!(
            "{}",
            side_by_side(&[(draw_node(node_input(idx).1), "input".into())])
        );
    }
    println!();
    let mut groups: Vec<(gmlg::ruleset::poly::Poly, Vec<u32>)> = Vec::new();
    for (o, p) in d {
        match groups.iter_mut().find(|(q, _)| q == p) {
            Some(g) => g.1.push(*o),
            None => groups.push((p.clone(), vec![*o])),
        }
    }
    for (b, (p, outs)) in groups.iter().enumerate() {
        let items: Vec<(Vec<String>, String)> = outs
            .iter()
            .map(|o| (draw_outcome(kind, *o), describe_outcome(kind, *o)))
            .collect();
        println!(
            "branch {b}: {} outcome(s), each p = {} = {:.4} (branch total {:.4})",
            outs.len(),
            p,
            p.eval(params),
            p.eval(params) * outs.len() as f64
        );
        print!("{}", side_by_side(&items));
        println!();
    }
}

pub fn run(c: RulesCmd) -> Result<ExitCode> {
    match c {
        RulesCmd::Check { rules } => check(rules),
        RulesCmd::Show {
            state,
            blocked,
            family,
            context,
            bulk_x,
            bulk_y,
            perched_x,
            perched_y,
            fluidized,
            params,
            rules,
        } => show(
            &state,
            ShowInput {
                blocked,
                family,
                context,
                bulk_x,
                bulk_y,
                perched_x,
                perched_y,
                fluidized,
            },
            &params,
            &rules,
        ),
        RulesCmd::Dump {
            format,
            rules,
            family,
        } => dump_cmd(format, rules, family),
        RulesCmd::Diff { a, b } => diff_cmd(&a, &b),
        RulesCmd::Audit { rules } => audit_cmd(rules),
        RulesCmd::Circuits { rules, json } => circuits_cmd(rules, json),
    }
}

fn check(rules: Option<PathBuf>) -> Result<ExitCode> {
    let dir = rules_or_default(rules)?;
    let c = compile(&dir)?;
    println!(
        "{}: valid rule set (rules hash {:016x})",
        dir.display(),
        c.tables.rules_hash()
    );
    for (f, x) in c.files.iter().zip(&c.expanded) {
        let valid = x.dists.iter().filter(|d| d.is_some()).count();
        let inv: Vec<&str> = f
            .invariants
            .iter()
            .map(|i| match i {
                gmlg::ruleset::parse::Inv::Mass => "mass",
                gmlg::ruleset::parse::Inv::Momentum => "momentum",
                gmlg::ruleset::parse::Inv::Energy => "energy",
            })
            .collect();
        println!(
            "  {:<10} {:>3} cases, {:>6} inputs expanded over {} context(s), {:>6} left to the default, invariants checked: mass{}",
            f.family.name(),
            x.cases,
            valid,
            x.table.n_ctx,
            x.by_default,
            inv.iter()
                .filter(|i| **i != "mass")
                .map(|i| format!(", {i}"))
                .collect::<String>()
        );
    }
    let random_support = c
        .tables
        .support
        .entries
        .iter()
        .any(|e| e & gmlg::ruleset::tables::DET == 0);
    match c.tables.memory {
        gmlg::ruleset::tables::MEMORY_OFF => {}
        m => println!(
            "  support memory: {}{}",
            if m == gmlg::ruleset::tables::MEMORY_INPUTS {
                "`memory inputs` (a random outcome is drawn when the node's support input changes, else kept)"
            } else if m == gmlg::ruleset::tables::MEMORY_CONTACTS {
                "`memory contacts` (a node's random number is drawn when its contacts change, fluidization aside, and every outcome is read with it)"
            } else {
                "`memory` (a random outcome is drawn when the node's support input changes or while it is fluidized, else kept)"
            },
            if random_support {
                ""
            } else {
                "; no effect here: every support outcome is certain"
            }
        ),
    }
    Ok(ExitCode::SUCCESS)
}

/// What `gmlg rules show` reads besides the state.
struct ShowInput {
    blocked: Option<u8>,
    family: FamilyArg,
    context: u8,
    bulk_x: bool,
    bulk_y: bool,
    perched_x: bool,
    perched_y: bool,
    fluidized: bool,
}

fn show(state: &str, s: ShowInput, params: &ParamArgs, rules: &RulesArg) -> Result<ExitCode> {
    let ShowInput {
        blocked,
        family,
        context,
        bulk_x,
        bulk_y,
        perched_x,
        perched_y,
        fluidized,
    } = s;
    let kind_of = |bulk: bool, perched: bool| if perched { 2 } else { bulk as u8 };
    let kind = family.kind();
    let dir = rules_or_default(rules.rules.clone())?;
    let c = compile(&dir)?;
    let p = params.params();
    let x = [p.p_k, p.p_mu, p.p_g];
    let idx = match kind {
        FamilyKind::Bond => {
            let t: Vec<&str> = state.split_whitespace().collect();
            let side = |s: &str| BOND_IN_NAMES.iter().position(|n| *n == s).map(|p| p as u8);
            match (
                t.first().and_then(|s| side(s)),
                t.get(1).and_then(|s| side(s)),
            ) {
                (Some(a), Some(b)) if a != SIDE_W && t.len() == 2 => {
                    bond_index(a, b, kind_of(bulk_x, perched_x), kind_of(bulk_y, perched_y))
                }
                _ => {
                    return Err(usage(format!(
                        "bond state '{state}': two sides X Y from 0, M, R (Y also W), e.g. \"M R\""
                    )));
                }
            }
        }
        FamilyKind::Support => {
            let t: Vec<&str> = state.split_whitespace().collect();
            let cl = |s: &str| CLASS_NAMES.iter().position(|n| *n == s).map(|p| p as u8);
            match (
                t.len(),
                t.first().and_then(|s| cl(s)),
                t.get(1).and_then(|s| cl(s)),
                t.get(2).and_then(|s| cl(s)),
            ) {
                (3, Some(a), Some(b), Some(d)) => support_index(fluidized, a, b, d),
                _ => {
                    return Err(usage(format!(
                        "support state '{state}': three classes SE S SW from {}",
                        CLASS_NAMES.join(", ")
                    )));
                }
            }
        }
        _ => {
            let mut st = parse_state(state).map_err(usage)?;
            if let Some(m) = blocked {
                st.hb |= m;
            }
            let t = &c.expanded[family_index(kind)].table;
            t.ctx_index(context) * NODE_INPUTS + st.index()
        }
    };
    show_dist(&c, kind, idx, x);
    Ok(ExitCode::SUCCESS)
}

/// A dump row as JSON (the fields of `DumpRow`, in its order).
fn dump_json(r: &DumpRow) -> serde_json::Value {
    let mut m = serde_json::Map::new();
    for (k, v) in [
        ("family", serde_json::Value::from(r.family.clone())),
        ("index", r.index.into()),
        ("context", r.context.into()),
        ("half_bonds", r.half_bonds.into()),
        ("node", r.node.into()),
        ("input", r.input.clone().into()),
        ("outcome", r.outcome.clone().into()),
        ("outcome_code", r.outcome_code.into()),
        ("probability", r.probability.clone().into()),
        ("branch", r.branch.into()),
        ("case", r.case.clone().into()),
        ("source", r.source.clone().into()),
    ] {
        m.insert(k.into(), v);
    }
    serde_json::Value::Object(m)
}

fn dump_cmd(
    format: DumpFormat,
    rules: Option<PathBuf>,
    family: Option<FamilyArg>,
) -> Result<ExitCode> {
    let dir = rules_or_default(rules)?;
    let c = compile(&dir)?;
    let fam = family.map(|f| f.kind().name().to_string());
    let rows: Vec<DumpRow> = dump(&c)
        .into_iter()
        .filter(|r| fam.as_ref().is_none_or(|f| *f == r.family))
        .collect();
    use std::io::Write;
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    match format {
        DumpFormat::Json => {
            let rows: Vec<serde_json::Value> = rows.iter().map(dump_json).collect();
            serde_json::to_writer(&mut out, &rows)?
        }
        DumpFormat::Markdown => {
            writeln!(
                out,
                "| family | index | context | input | branch | outcome | p | case | source |"
            )?;
            writeln!(out, "|---|---|---|---|---|---|---|---|---|")?;
            for r in &rows {
                writeln!(
                    out,
                    "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    r.family,
                    r.index,
                    r.context,
                    r.input,
                    r.branch,
                    r.outcome,
                    r.probability,
                    r.case,
                    r.source
                )?;
            }
        }
        DumpFormat::Csv => {
            writeln!(
                out,
                "family,index,context,half_bonds,node,input,branch,outcome,outcome_code,probability,case,source"
            )?;
            for r in &rows {
                writeln!(
                    out,
                    "{},{},{},{},{},\"{}\",{},\"{}\",{},\"{}\",\"{}\",\"{}\"",
                    r.family,
                    r.index,
                    r.context,
                    r.half_bonds,
                    r.node,
                    r.input,
                    r.branch,
                    r.outcome,
                    r.outcome_code,
                    r.probability,
                    r.case,
                    r.source
                )?;
            }
        }
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

fn diff_cmd(a: &Path, b: &Path) -> Result<ExitCode> {
    rules_dir("", a)?;
    rules_dir("", b)?;
    let (ca, cb) = (compile(a)?, compile(b)?);
    let d = diff(&ca, &cb);
    for e in &d {
        let fmt = |v: &[(u32, gmlg::ruleset::poly::Poly)]| {
            if v.is_empty() {
                return "(not an input in this layout)".to_string();
            }
            v.iter()
                .map(|(o, p)| format!("{} [{}]", describe_outcome(e.family, *o), p))
                .collect::<Vec<_>>()
                .join(" | ")
        };
        println!("{} {} (index {}):", e.family.name(), e.input, e.index);
        if e.family.is_node() {
            print!(
                "{}",
                side_by_side(&[(draw_node(node_input(e.index).1), "input".into())])
            );
        }
        println!("  {}: {}", a.display(), fmt(&e.a));
        println!("  {}: {}", b.display(), fmt(&e.b));
    }
    println!("{} input(s) differ", d.len());
    Ok(ExitCode::SUCCESS)
}

fn audit_cmd(rules: Option<PathBuf>) -> Result<ExitCode> {
    let dir = rules_or_default(rules)?;
    let c = compile(&dir)?;
    let a = audit(&c);
    let mut per: std::collections::BTreeMap<String, usize> = Default::default();
    for (e, prov) in &a {
        *per.entry(format!("{} via {prov}", e.family.name()))
            .or_default() += 1;
        let fmt = |v: &[(u32, gmlg::ruleset::poly::Poly)]| {
            v.iter()
                .map(|(o, p)| format!("{} [{}]", describe_outcome(e.family, *o), p))
                .collect::<Vec<_>>()
                .join(" | ")
        };
        println!(
            "{} {}: {prov}\n  rules:      {}\n  principles: {}",
            e.family.name(),
            e.input,
            fmt(&e.a),
            fmt(&e.b)
        );
    }
    println!(
        "\n{} entries deviate from the principles (gravity has no principle derivation in MODEL.md and is not audited):",
        a.len()
    );
    for (k, n) in per {
        println!("  {n:>5}  {k}");
    }
    Ok(ExitCode::SUCCESS)
}

fn circuits_cmd(rules: Option<PathBuf>, json: bool) -> Result<ExitCode> {
    use gmlg::ruleset::circuit::Circuit;
    let (what, tables, circuits) = match rules {
        Some(d) => {
            rules_dir("--rules ", &d)?;
            let c = compile(&d)?;
            let circuits: Vec<Circuit> = c
                .tables
                .families()
                .iter()
                .map(|(_, f)| Circuit::synthesize(f))
                .collect();
            (d.display().to_string(), c.tables, circuits)
        }
        None => (
            "built-in (synthesized by build.rs from rules/)".to_string(),
            gmlg::engine::builtin::tables().clone(),
            gmlg::engine::builtin::circuits().to_vec(),
        ),
    };
    let mut rows = Vec::new();
    for ((name, f), c) in tables.families().into_iter().zip(&circuits) {
        if let Err(m) = c.check(f) {
            return Err(Failure {
                msg: format!("{what}: the {name} circuit does not reproduce its table: {m}"),
                code: 1,
            }
            .into());
        }
        rows.push((name, c, Circuit::care_points(f)));
    }
    if json {
        let v: Vec<serde_json::Value> = rows
            .iter()
            .map(|(name, c, care)| {
                serde_json::json!({
                    "family": name,
                    "nodes": c.nodes.len(),
                    "operations": c.operations(),
                    "depth": c.depth(),
                    "input_bits": c.input_bits,
                    "branch_bits": c.branch_bits,
                    "pick_bits": c.pick_bits,
                    "outputs": c.outputs.len(),
                    "care_points_checked": care,
                    "fnv1a": format!("{:016x}", gmlg::ruleset::tables::fnv1a(
                        &c.to_words().iter().flat_map(|w| w.to_le_bytes()).collect::<Vec<u8>>()
                    )),
                })
            })
            .collect();
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{what}: rule circuits (rules hash {:016x}), each checked on every care point of its table",
        tables.rules_hash()
    );
    println!(
        "  {:<10} {:>21} {:>6} {:>11} {:>9} {:>6} {:>8} {:>12}",
        "family",
        "variables (in+br+out)",
        "nodes",
        "operations",
        "per site",
        "depth",
        "outputs",
        "care points"
    );
    let (mut nodes, mut ops) = (0, 0);
    for (name, c, care) in &rows {
        nodes += c.nodes.len();
        ops += c.operations();
        println!(
            "  {:<10} {:>21} {:>6} {:>11} {:>9.1} {:>6} {:>8} {:>12}",
            name,
            format!(
                "{} ({}+{}+{})",
                c.n_vars(),
                c.input_bits,
                c.branch_bits,
                c.pick_bits
            ),
            c.nodes.len(),
            c.operations(),
            c.operations() as f64 / 64.0,
            c.depth(),
            c.outputs.len(),
            care
        );
    }
    println!(
        "  {:<10} {:>21} {:>6} {:>11} {:>9.1}",
        "total",
        "",
        nodes,
        ops,
        ops as f64 / 64.0
    );
    Ok(ExitCode::SUCCESS)
}
