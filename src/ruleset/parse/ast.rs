//! The syntax tree of a rule file: what `parse_file` produces and the expander reads. Kept
//! apart from the parser so that the expander depends on the data, not on how it is read.

use super::RuleError;
use crate::ruleset::lattice::{ALL_BOND_KINDS, ALL_CLASSES, NodeState};
use crate::ruleset::poly::Poly;

/// Source location of a construct.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Loc {
    pub line: usize,
    pub col: usize,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FamilyKind {
    Collision,
    Friction,
    Gravity,
    Bond,
    Support,
}

impl FamilyKind {
    pub const ALL: [FamilyKind; 5] = [
        FamilyKind::Collision,
        FamilyKind::Friction,
        FamilyKind::Gravity,
        FamilyKind::Bond,
        FamilyKind::Support,
    ];
    pub fn name(self) -> &'static str {
        match self {
            FamilyKind::Collision => "collision",
            FamilyKind::Friction => "friction",
            FamilyKind::Gravity => "gravity",
            FamilyKind::Bond => "bond",
            FamilyKind::Support => "support",
        }
    }
    pub fn from_name(s: &str) -> Option<FamilyKind> {
        FamilyKind::ALL.into_iter().find(|f| f.name() == s)
    }
    pub fn is_node(self) -> bool {
        matches!(
            self,
            FamilyKind::Collision | FamilyKind::Friction | FamilyKind::Gravity
        )
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SymSpec {
    /// 6 rotations × mirror.
    D6,
    /// Left-right mirror only (families that see gravity).
    Mirror,
    /// X ↔ Y exchange (bond family).
    Swap,
    None,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inv {
    Mass,
    Momentum,
    Energy,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Cmp {
    Eq,
    Ge,
    Le,
}

impl Cmp {
    pub fn test(self, a: u32, b: u32) -> bool {
        match self {
            Cmp::Eq => a == b,
            Cmp::Ge => a >= b,
            Cmp::Le => a <= b,
        }
    }
}

/// Slot bits of a node pattern: 0..5 movers, 6 centre, 7..12 rest on half-bond d. The
/// default cares about nothing and so matches every node.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct NodePattern {
    pub care: u16,
    pub val: u16,
    pub ctx_care: u8,
    pub ctx_val: u8,
    pub movers: Option<(Cmp, u32)>,
    pub rest: Option<(Cmp, u32)>,
}

/// A node state as pattern slots (see `NodePattern`).
pub fn slots_of(s: NodeState) -> u16 {
    (s.node & 0x7f) as u16 | ((s.hb & 0x3f) as u16) << 7
}
/// Inverse of `slots_of`.
pub fn state_of_slots(v: u16) -> NodeState {
    NodeState::new((v & 0x7f) as u8, ((v >> 7) & 0x3f) as u8)
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DeriveKind {
    Elastic,
    Inelastic,
}

/// One outcome of a node-family branch.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NodeOut {
    /// The listed particles; slots the pattern leaves open (`?`, `*`) are copied.
    Literal(u16),
    Same,
    /// The listed movers (all when `None`) come to rest by the placement rule.
    Stop(Option<u8>),
    Derive(DeriveKind),
    /// One rest particle of the node becomes a mover in each of these directions (a bit set of
    /// directions, `release D [D ...]`; a direction whose mover slot or half-bond is taken, or
    /// for which no rest particle is left, releases nothing).
    Release(u8),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Outcome {
    Node {
        op: NodeOut,
        fluidize: bool,
    },
    /// X side, Y side (`SIDE_*`: 0, A, R, W), fluidize X, fluidize Y.
    Bond {
        x: u8,
        y: u8,
        fx: bool,
        fy: bool,
    },
    /// Support: 0 loose, 1 bulk, 2 perched (`SUPPORT_OUT_NAMES`).
    Support(u8),
}

#[derive(Debug, Clone)]
pub struct Branch {
    pub prob: Poly,
    pub loc: Loc,
    pub outcomes: Vec<(Outcome, Loc)>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BondPattern {
    /// Allowed X sides (bit per SIDE_* value) and Y sides.
    pub x: u8,
    pub y: u8,
    /// Allowed kinds (bit per `lattice::BOND_KIND_NAMES` index) of X and Y: `bulk(X)` allows
    /// bulk and perched, `perched(X)` perched only, `!` the complement.
    pub kx: u8,
    pub ky: u8,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SupportPattern {
    pub fluid: Option<bool>,
    /// Allowed classes (bit per class) of SE, S, SW.
    pub se: u8,
    pub s: u8,
    pub sw: u8,
}

impl SupportPattern {
    /// Every support input: either flag, every class on every side.
    pub const ANY: SupportPattern = SupportPattern {
        fluid: None,
        se: ALL_CLASSES,
        s: ALL_CLASSES,
        sw: ALL_CLASSES,
    };
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Pattern {
    Node(NodePattern),
    Bond(BondPattern),
    Support(SupportPattern),
}

impl Pattern {
    /// The pattern of a family that matches every input (a default's).
    pub fn any(kind: FamilyKind) -> Pattern {
        match kind {
            FamilyKind::Bond => Pattern::Bond(BondPattern {
                x: 7,
                y: 15,
                kx: ALL_BOND_KINDS,
                ky: ALL_BOND_KINDS,
            }),
            FamilyKind::Support => Pattern::Support(SupportPattern::ANY),
            _ => Pattern::Node(NodePattern::default()),
        }
    }
}

#[derive(Debug, Clone)]
pub struct Case {
    pub name: String,
    pub desc: String,
    pub loc: Loc,
    pub symmetry: Option<SymSpec>,
    pub keeps: Option<Vec<Inv>>,
    pub pattern: Option<(Pattern, Loc)>,
    pub branches: Vec<Branch>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EachAction {
    Keep,
    Stop,
    Turn(usize),
}

#[derive(Debug, Clone)]
pub struct EachBranch {
    pub prob: Poly,
    pub loc: Loc,
    pub action: EachAction,
    pub fluidize: bool,
}

/// A per-mover rule: every mover whose direction is listed acts independently.
#[derive(Debug, Clone)]
pub struct Each {
    pub dirs: u8,
    pub desc: String,
    pub loc: Loc,
    pub branches: Vec<EachBranch>,
}

#[derive(Debug, Clone)]
pub enum DefaultRule {
    Same,
    Each,
    Branches(Vec<Branch>),
    Support(u8),
}

#[derive(Debug, Clone)]
pub struct Pass {
    pub name: String,
    pub loc: Loc,
    pub cases: Vec<Case>,
    pub eaches: Vec<Each>,
    pub default: Option<(DefaultRule, Loc)>,
}

impl Pass {
    /// A pass with nothing in it yet.
    pub fn new(name: String, loc: Loc) -> Pass {
        Pass {
            name,
            loc,
            cases: vec![],
            eaches: vec![],
            default: None,
        }
    }
}

/// A parsed rule file.
#[derive(Debug, Clone)]
pub struct RuleFile {
    pub path: String,
    pub family: FamilyKind,
    pub family_loc: Loc,
    pub symmetry: SymSpec,
    pub context: Vec<u8>,
    pub invariants: Vec<Inv>,
    pub persist: Option<(Poly, String, Loc)>,
    /// Support memory (`memory` line of the support family): 0 off, else a
    /// `tables::MEMORY_*` mode, with where it was declared.
    pub memory: Option<(u8, Loc)>,
    pub passes: Vec<Pass>,
    /// Lines of the source, for carets in later (expansion) errors.
    pub lines: Vec<String>,
}

impl RuleFile {
    pub fn err(&self, loc: Loc, msg: impl Into<String>) -> RuleError {
        RuleError {
            path: self.path.clone(),
            line: loc.line,
            col: loc.col.max(1),
            msg: msg.into(),
            source_line: self
                .lines
                .get(loc.line.wrapping_sub(1))
                .cloned()
                .unwrap_or_default(),
        }
    }
}
