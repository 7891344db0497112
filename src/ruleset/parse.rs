//! Parser for the `.rules` format (taught in `rules/README.md`). Every error carries the
//! file, line and column it is about; input size, line length and nesting are bounded, so a
//! hostile file gives an error, never a panic or a runaway.

use super::lattice::*;
use super::poly::{Overflow, PARAM_NAMES, Poly, Rat};
use std::collections::BTreeMap;
use std::fmt;

/// Largest rule file accepted, in bytes.
pub const MAX_FILE_BYTES: usize = 1 << 20;
/// Longest line accepted, in characters.
pub const MAX_LINE_CHARS: usize = 1000;
/// Deepest parenthesis nesting accepted in an expression.
pub const MAX_NESTING: usize = 32;

/// A located error in a rule file: `path:line:column: message`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RuleError {
    pub path: String,
    pub line: usize,
    pub col: usize,
    pub msg: String,
    /// The offending source line (empty when not applicable).
    pub source_line: String,
}

impl fmt::Display for RuleError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}: {}", self.path, self.line, self.col, self.msg)
    }
}

impl std::error::Error for RuleError {}

impl RuleError {
    /// The error with the offending line and a caret under the column.
    pub fn with_caret(&self) -> String {
        if self.source_line.is_empty() {
            return self.to_string();
        }
        let pad: String = self
            .source_line
            .chars()
            .take(self.col.saturating_sub(1))
            .map(|c| if c == '\t' { '\t' } else { ' ' })
            .collect();
        format!("{}\n    {}\n    {}^", self, self.source_line, pad)
    }
}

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

/// Slot bits of a node pattern: 0..5 movers, 6 centre, 7..12 rest on half-bond d.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NodePattern {
    pub care: u16,
    pub val: u16,
    pub ctx_care: u8,
    pub ctx_val: u8,
    pub movers: Option<(Cmp, u32)>,
    pub rest: Option<(Cmp, u32)>,
}

pub fn slots_of(s: NodeState) -> u16 {
    (s.node & 0x7f) as u16 | ((s.hb & 0x3f) as u16) << 7
}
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
    /// Support: the node is bulk (true) or loose.
    Support(u8),
}

#[derive(Debug, Clone)]
pub struct Branch {
    pub prob: Poly,
    pub prob_text: String,
    pub loc: Loc,
    pub outcomes: Vec<(Outcome, Loc)>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BondPattern {
    /// Allowed X sides (bit per SIDE_* value) and Y sides.
    pub x: u8,
    pub y: u8,
    pub bx: Option<bool>,
    pub by: Option<bool>,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SupportPattern {
    pub fluid: Option<bool>,
    /// Allowed classes (bit per class) of SE, S, SW.
    pub se: u8,
    pub s: u8,
    pub sw: u8,
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Pattern {
    Node(NodePattern),
    Bond(BondPattern),
    Support(SupportPattern),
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

#[derive(Debug, Clone)]
struct Tok {
    text: String,
    col: usize,
    quoted: bool,
}

fn tokenize(line: &str) -> Result<Vec<Tok>, (usize, String)> {
    let chars: Vec<char> = line.chars().collect();
    let mut toks = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c == '#' {
            break;
        }
        if c.is_whitespace() {
            i += 1;
            continue;
        }
        if c == '"' {
            let start = i;
            i += 1;
            let mut s = String::new();
            while i < chars.len() && chars[i] != '"' {
                s.push(chars[i]);
                i += 1;
            }
            if i >= chars.len() {
                return Err((start + 1, "unterminated string (missing closing \")".into()));
            }
            i += 1;
            toks.push(Tok {
                text: s,
                col: start + 1,
                quoted: true,
            });
            continue;
        }
        if c == '|' {
            toks.push(Tok {
                text: "|".into(),
                col: i + 1,
                quoted: false,
            });
            i += 1;
            continue;
        }
        if c == '-' && i + 1 < chars.len() && chars[i + 1] == '>' {
            toks.push(Tok {
                text: "->".into(),
                col: i + 1,
                quoted: false,
            });
            i += 2;
            continue;
        }
        if c.is_control() {
            return Err((
                i + 1,
                format!("unexpected control character U+{:04X}", c as u32),
            ));
        }
        let start = i;
        let mut s = String::new();
        while i < chars.len() {
            let c = chars[i];
            if c.is_whitespace() || c == '#' || c == '"' || c == '|' {
                break;
            }
            if c == '-' && i + 1 < chars.len() && chars[i + 1] == '>' {
                break;
            }
            s.push(c);
            i += 1;
        }
        toks.push(Tok {
            text: s,
            col: start + 1,
            quoted: false,
        });
    }
    Ok(toks)
}

/// Recursive-descent parser of probability expressions.
struct ExprParser<'a> {
    chars: Vec<char>,
    pos: usize,
    base_col: usize,
    lets: &'a BTreeMap<String, Poly>,
    depth: usize,
}

type PErr = (usize, String);

impl ExprParser<'_> {
    fn col(&self) -> usize {
        self.base_col + self.pos
    }
    fn skip_ws(&mut self) {
        while self.pos < self.chars.len() && self.chars[self.pos].is_whitespace() {
            self.pos += 1;
        }
    }
    fn peek(&mut self) -> Option<char> {
        self.skip_ws();
        self.chars.get(self.pos).copied()
    }
    fn ovf(&self) -> PErr {
        (
            self.col(),
            "expression too large to evaluate exactly".into(),
        )
    }
    fn parse_all(&mut self) -> Result<Poly, PErr> {
        let p = self.sum()?;
        if let Some(c) = self.peek() {
            return Err((self.col(), format!("unexpected '{c}' in expression")));
        }
        Ok(p)
    }
    fn sum(&mut self) -> Result<Poly, PErr> {
        let mut acc = self.product()?;
        loop {
            match self.peek() {
                Some('+') => {
                    self.pos += 1;
                    let r = self.product()?;
                    acc = acc.add(&r).map_err(|_: Overflow| self.ovf())?;
                }
                Some('-') => {
                    self.pos += 1;
                    let r = self.product()?;
                    acc = acc.sub(&r).map_err(|_| self.ovf())?;
                }
                _ => return Ok(acc),
            }
        }
    }
    fn product(&mut self) -> Result<Poly, PErr> {
        let mut acc = self.power()?;
        loop {
            match self.peek() {
                Some('*') => {
                    self.pos += 1;
                    let r = self.power()?;
                    acc = acc.mul(&r).map_err(|_| self.ovf())?;
                }
                Some('/') => {
                    self.pos += 1;
                    let col = self.col();
                    let r = self.power()?;
                    let c = match r.terms.len() {
                        1 if r.terms.contains_key(&[0, 0, 0]) => r.terms[&[0, 0, 0]],
                        0 => return Err((col, "division by zero".into())),
                        _ => return Err((col, "division is only by a constant".into())),
                    };
                    let inv =
                        Rat::new(c.den, c.num).ok_or((col, "division by zero".to_string()))?;
                    acc = acc.scale(inv).map_err(|_| self.ovf())?;
                }
                _ => return Ok(acc),
            }
        }
    }
    fn power(&mut self) -> Result<Poly, PErr> {
        let base = self.unary()?;
        if self.peek() == Some('^') {
            self.pos += 1;
            self.skip_ws();
            let col = self.col();
            let mut n = 0u32;
            let mut any = false;
            while let Some(c) = self.chars.get(self.pos).filter(|c| c.is_ascii_digit()) {
                n = n
                    .saturating_mul(10)
                    .saturating_add(c.to_digit(10).unwrap_or(0));
                self.pos += 1;
                any = true;
            }
            if !any {
                return Err((col, "expected an integer exponent after '^'".into()));
            }
            if n > 16 {
                return Err((col, format!("exponent {n} too large (at most 16)")));
            }
            let mut r = Poly::one();
            for _ in 0..n {
                r = r.mul(&base).map_err(|_| self.ovf())?;
            }
            return Ok(r);
        }
        Ok(base)
    }
    fn unary(&mut self) -> Result<Poly, PErr> {
        match self.peek() {
            Some('-') => {
                self.pos += 1;
                Ok(self.unary()?.neg())
            }
            Some('(') => {
                let col = self.col();
                self.depth += 1;
                if self.depth > MAX_NESTING {
                    return Err((
                        col,
                        format!("expression nested deeper than {MAX_NESTING} parentheses"),
                    ));
                }
                self.pos += 1;
                let p = self.sum()?;
                if self.peek() != Some(')') {
                    return Err((self.col(), "expected ')'".into()));
                }
                self.pos += 1;
                self.depth -= 1;
                Ok(p)
            }
            Some(c) if c.is_ascii_digit() || c == '.' => self.number(),
            Some(c) if c.is_alphabetic() || c == '_' => {
                let col = self.col();
                let mut s = String::new();
                while let Some(c) = self
                    .chars
                    .get(self.pos)
                    .filter(|c| c.is_alphanumeric() || **c == '_')
                {
                    s.push(*c);
                    self.pos += 1;
                }
                if let Some(i) = PARAM_NAMES.iter().position(|n| *n == s) {
                    return Ok(Poly::var(i));
                }
                if let Some(p) = self.lets.get(&s) {
                    return Ok(p.clone());
                }
                Err((
                    col,
                    format!(
                        "unknown parameter '{s}' (known: p_k, p_mu, p_g and names defined by `let`)"
                    ),
                ))
            }
            Some(c) => Err((self.col(), format!("unexpected '{c}' in expression"))),
            None => Err((self.col(), "expression expected".into())),
        }
    }
    fn number(&mut self) -> Result<Poly, PErr> {
        let col = self.col();
        let mut int: i128 = 0;
        let mut den: i128 = 1;
        let mut digits = 0;
        let mut seen_dot = false;
        while let Some(c) = self.chars.get(self.pos).copied() {
            if c.is_ascii_digit() {
                digits += 1;
                if digits > 18 {
                    return Err((col, "number has too many digits (at most 18)".into()));
                }
                int = int * 10 + c.to_digit(10).unwrap_or(0) as i128;
                if seen_dot {
                    den *= 10;
                }
            } else if c == '.' && !seen_dot {
                seen_dot = true;
            } else {
                break;
            }
            self.pos += 1;
        }
        if digits == 0 {
            return Err((col, "malformed number".into()));
        }
        Ok(Poly::constant(
            Rat::new(int, den).ok_or((col, "malformed number".to_string()))?,
        ))
    }
}

/// Parse an expression; `base_col` is the 1-based column of its first character.
pub fn parse_expr(
    text: &str,
    base_col: usize,
    lets: &BTreeMap<String, Poly>,
) -> Result<Poly, (usize, String)> {
    let mut p = ExprParser {
        chars: text.chars().collect(),
        pos: 0,
        base_col,
        lets,
        depth: 0,
    };
    p.parse_all()
}

enum Block {
    None,
    Case(usize),
    Each(usize),
    Default,
}

struct Parser {
    file: RuleFile,
    lets: BTreeMap<String, Poly>,
    block: Block,
    seen_family: bool,
    explicit_passes: bool,
    line_no: usize,
}

fn parse_sym(s: &str) -> Option<SymSpec> {
    match s {
        "D6" | "d6" => Some(SymSpec::D6),
        "mirror" => Some(SymSpec::Mirror),
        "swap" => Some(SymSpec::Swap),
        "none" => Some(SymSpec::None),
        _ => None,
    }
}

fn parse_inv(t: &Tok) -> Result<Inv, PErr> {
    match t.text.as_str() {
        "mass" => Ok(Inv::Mass),
        "momentum" => Ok(Inv::Momentum),
        "energy" => Ok(Inv::Energy),
        o => Err((
            t.col,
            format!("unknown invariant '{o}' (known: mass, momentum, energy)"),
        )),
    }
}

fn parse_ctx_token(s: &str) -> Option<u8> {
    CTX_NAMES.iter().position(|n| *n == s).map(|i| i as u8)
}

fn parse_dirs(t: &Tok) -> Result<u8, PErr> {
    if t.text == "*" {
        return Ok(0x3f);
    }
    let mut m = 0u8;
    for part in t.text.split(',') {
        let d = dir_from_name(part).ok_or((
            t.col,
            format!("unknown direction '{part}' (known: N NE SE S SW NW, or c0..c5)"),
        ))?;
        m |= 1 << d;
    }
    Ok(m)
}

impl Parser {
    fn loc(&self, col: usize) -> Loc {
        Loc {
            line: self.line_no,
            col,
        }
    }
    fn e(&self, col: usize, msg: impl Into<String>) -> RuleError {
        self.file.err(self.loc(col), msg)
    }
    fn pass_mut(&mut self) -> &mut Pass {
        if self.file.passes.is_empty() {
            self.file.passes.push(Pass {
                name: "main".into(),
                loc: self.file.family_loc,
                cases: vec![],
                eaches: vec![],
                default: None,
            });
        }
        self.file.passes.last_mut().expect("a pass exists")
    }

    fn line(&mut self, toks: Vec<Tok>) -> Result<(), RuleError> {
        let first = &toks[0];
        let kw = first.text.as_str();
        if !self.seen_family && kw != "family" {
            return Err(self.e(
                first.col,
                format!("expected `family NAME` as the first directive, found '{kw}'"),
            ));
        }
        if let Some(arrow) = toks.iter().position(|t| t.text == "->") {
            return self.branch_line(&toks, arrow);
        }
        match kw {
            "family" => {
                if self.seen_family {
                    return Err(self.e(first.col, "`family` given twice"));
                }
                let name = toks
                    .get(1)
                    .ok_or_else(|| self.e(first.col, "`family` needs a name"))?;
                let f = FamilyKind::from_name(&name.text).ok_or_else(|| {
                    self.e(name.col, format!("unknown family '{}' (known: collision, friction, gravity, bond, support)", name.text))
                })?;
                self.expect_end(&toks, 2)?;
                self.file.family = f;
                self.file.family_loc = self.loc(first.col);
                self.file.symmetry = match f {
                    FamilyKind::Collision | FamilyKind::Friction => SymSpec::D6,
                    FamilyKind::Gravity | FamilyKind::Support => SymSpec::Mirror,
                    FamilyKind::Bond => SymSpec::Swap,
                };
                self.file.invariants = match f {
                    FamilyKind::Collision | FamilyKind::Bond => {
                        vec![Inv::Mass, Inv::Momentum, Inv::Energy]
                    }
                    FamilyKind::Friction | FamilyKind::Gravity => vec![Inv::Mass],
                    FamilyKind::Support => vec![],
                };
                self.seen_family = true;
                self.block = Block::None;
            }
            "symmetry" => {
                let t = toks.get(1).ok_or_else(|| {
                    self.e(first.col, "`symmetry` needs D6, mirror, swap or none")
                })?;
                let s = parse_sym(&t.text).ok_or_else(|| {
                    self.e(
                        t.col,
                        format!(
                            "unknown symmetry '{}' (known: D6, mirror, swap, none)",
                            t.text
                        ),
                    )
                })?;
                self.check_sym_allowed(s, t.col)?;
                self.expect_end(&toks, 2)?;
                self.file.symmetry = s;
                self.block = Block::None;
            }
            "context" => {
                if !self.file.family.is_node() {
                    return Err(self.e(
                        first.col,
                        "`context` applies to node families (collision, friction, gravity) only",
                    ));
                }
                let mut ctx = Vec::new();
                for t in &toks[1..] {
                    let c = parse_ctx_token(&t.text).ok_or_else(|| {
                        self.e(
                            t.col,
                            format!(
                                "unknown context '{}' (known: {})",
                                t.text,
                                CTX_NAMES.join(", ")
                            ),
                        )
                    })?;
                    if ctx.contains(&c) {
                        return Err(self.e(t.col, format!("context '{}' listed twice", t.text)));
                    }
                    ctx.push(c);
                }
                ctx.sort();
                self.file.context = ctx;
                self.block = Block::None;
            }
            "invariants" => {
                let mut v = Vec::new();
                for t in &toks[1..] {
                    v.push(parse_inv(t).map_err(|(c, m)| self.e(c, m))?);
                }
                self.file.invariants = v;
                self.block = Block::None;
            }
            "let" => {
                let name = toks
                    .get(1)
                    .ok_or_else(|| self.e(first.col, "`let` needs NAME = EXPRESSION"))?;
                let ok = name
                    .text
                    .chars()
                    .next()
                    .is_some_and(|c| c.is_alphabetic() || c == '_')
                    && name.text.chars().all(|c| c.is_alphanumeric() || c == '_');
                if !ok {
                    return Err(self.e(name.col, format!("'{}' is not a valid name", name.text)));
                }
                if PARAM_NAMES.contains(&name.text.as_str()) {
                    return Err(self.e(
                        name.col,
                        format!("'{}' is a parameter and cannot be redefined", name.text),
                    ));
                }
                if toks.get(2).map(|t| t.text.as_str()) != Some("=") {
                    return Err(self.e(
                        toks.get(2).map_or(name.col + name.text.len(), |t| t.col),
                        "expected '=' after the name",
                    ));
                }
                let (text, col) = self.rejoin(&toks[3..], toks[2].col + 1)?;
                let p = parse_expr(&text, col, &self.lets).map_err(|(c, m)| self.e(c, m))?;
                self.lets.insert(name.text.clone(), p);
                self.block = Block::None;
            }
            "persist" => {
                if self.file.family != FamilyKind::Support {
                    return Err(self.e(first.col, "`persist` belongs to the support family"));
                }
                let (text, col) = self.rejoin(&toks[1..], first.col + 7)?;
                let p = parse_expr(&text, col, &self.lets).map_err(|(c, m)| self.e(c, m))?;
                self.file.persist = Some((p, text, self.loc(col)));
                self.block = Block::None;
            }
            "memory" => {
                if self.file.family != FamilyKind::Support {
                    return Err(self.e(first.col, "`memory` belongs to the support family"));
                }
                if let Some((_, l)) = self.file.memory {
                    return Err(self.e(
                        first.col,
                        format!("`memory` declared twice (first on line {})", l.line),
                    ));
                }
                let mode = match toks.get(1) {
                    None => super::tables::MEMORY_FLUID,
                    Some(t) if t.text == "inputs" => super::tables::MEMORY_INPUTS,
                    Some(t) if t.text == "contacts" => super::tables::MEMORY_CONTACTS,
                    Some(t) => {
                        return Err(self.e(
                            t.col,
                            format!(
                                "unknown memory mode '{}' (expected `memory`, `memory inputs` or `memory contacts`)",
                                t.text
                            ),
                        ));
                    }
                };
                self.expect_end(&toks, 2)?;
                self.file.memory = Some((mode, self.loc(first.col)));
                self.block = Block::None;
            }
            "pass" => {
                let name = toks
                    .get(1)
                    .ok_or_else(|| self.e(first.col, "`pass` needs a name"))?;
                self.expect_end(&toks, 2)?;
                if !self.explicit_passes && !self.file.passes.is_empty() {
                    return Err(self.e(
                        first.col,
                        "`pass` must come before any case, each or default",
                    ));
                }
                if self.file.passes.iter().any(|p| p.name == name.text) {
                    return Err(self.e(name.col, format!("pass '{}' defined twice", name.text)));
                }
                self.explicit_passes = true;
                self.file.passes.push(Pass {
                    name: name.text.clone(),
                    loc: self.loc(first.col),
                    cases: vec![],
                    eaches: vec![],
                    default: None,
                });
                self.block = Block::None;
            }
            "case" => self.case_line(&toks)?,
            "each" => {
                if !self.file.family.is_node() {
                    return Err(self.e(first.col, "`each` applies to node families only"));
                }
                let dirs = toks.get(1).ok_or_else(|| {
                    self.e(
                        first.col,
                        "`each` needs directions, e.g. `each N,NE` or `each *`",
                    )
                })?;
                let m = parse_dirs(dirs).map_err(|(c, m)| self.e(c, m))?;
                let mut desc = String::new();
                for t in &toks[2..] {
                    if t.quoted && desc.is_empty() {
                        desc = t.text.clone();
                    } else {
                        return Err(self.e(t.col, format!("unexpected '{}' after `each`", t.text)));
                    }
                }
                let loc = self.loc(first.col);
                let p = self.pass_mut();
                p.eaches.push(Each {
                    dirs: m,
                    desc,
                    loc,
                    branches: vec![],
                });
                self.block = Block::Each(self.pass_mut().eaches.len() - 1);
            }
            "default" => {
                let loc = self.loc(first.col);
                if self.pass_mut().default.is_some() {
                    return Err(self.e(first.col, "this pass already has a default"));
                }
                let rule = match toks.get(1).map(|t| t.text.as_str()) {
                    None => DefaultRule::Branches(vec![]),
                    Some("same") if self.file.family != FamilyKind::Support => DefaultRule::Same,
                    Some("each") if self.file.family.is_node() => DefaultRule::Each,
                    Some("loose") if self.file.family == FamilyKind::Support => {
                        DefaultRule::Support(0)
                    }
                    Some("bulk") if self.file.family == FamilyKind::Support => {
                        DefaultRule::Support(1)
                    }
                    Some("perched") if self.file.family == FamilyKind::Support => {
                        DefaultRule::Support(2)
                    }
                    Some(o) => {
                        let allowed = if self.file.family == FamilyKind::Support {
                            "loose, bulk, perched"
                        } else if self.file.family.is_node() {
                            "same, each"
                        } else {
                            "same"
                        };
                        return Err(self.e(
                            toks[1].col,
                            format!(
                                "unknown default '{o}' (known: {allowed}, or branch lines below)"
                            ),
                        ));
                    }
                };
                self.expect_end(&toks, if toks.len() > 1 { 2 } else { 1 })?;
                let is_branches = matches!(rule, DefaultRule::Branches(_));
                self.pass_mut().default = Some((rule, loc));
                self.block = if is_branches {
                    Block::Default
                } else {
                    Block::None
                };
            }
            "when" => {
                let Block::Case(i) = self.block else {
                    return Err(self.e(first.col, "`when` outside a case"));
                };
                let pat = self.pattern(&toks[1..], first.col)?;
                let loc = self.loc(first.col);
                let case = &mut self.pass_mut().cases[i];
                if case.pattern.is_some() {
                    return Err(self.file.err(loc, "this case already has a `when` line"));
                }
                case.pattern = Some((pat, loc));
            }
            other => {
                return Err(self.e(
                    first.col,
                    format!("unknown directive '{other}' (expected family, symmetry, context, invariants, let, persist, memory, pass, case, each, default, when, or a branch `EXPR -> OUTCOME`)"),
                ));
            }
        }
        Ok(())
    }

    fn check_sym_allowed(&self, s: SymSpec, col: usize) -> Result<(), RuleError> {
        let fam = self.file.family;
        let ok = match fam {
            FamilyKind::Bond => matches!(s, SymSpec::Swap | SymSpec::None),
            FamilyKind::Support => matches!(s, SymSpec::Mirror | SymSpec::None),
            _ => !matches!(s, SymSpec::Swap),
        };
        if !ok {
            let allowed = match fam {
                FamilyKind::Bond => "swap or none",
                FamilyKind::Support => "mirror or none",
                _ => "D6, mirror or none",
            };
            return Err(self.e(
                col,
                format!(
                    "symmetry not allowed in the {} family (allowed: {allowed})",
                    fam.name()
                ),
            ));
        }
        Ok(())
    }

    fn expect_end(&self, toks: &[Tok], n: usize) -> Result<(), RuleError> {
        if let Some(t) = toks.get(n) {
            return Err(self.e(t.col, format!("unexpected '{}'", t.text)));
        }
        Ok(())
    }

    /// Re-join tokens into expression text (tokens never contain spaces, so column offsets
    /// are recovered from the first token).
    fn rejoin(&self, toks: &[Tok], fallback_col: usize) -> Result<(String, usize), RuleError> {
        if toks.is_empty() {
            return Err(self.e(fallback_col, "expression expected"));
        }
        let start = toks[0].col;
        let mut s = String::new();
        for t in toks {
            if t.quoted || t.text == "|" || t.text == "->" {
                return Err(self.e(t.col, format!("unexpected '{}' in expression", t.text)));
            }
            while start + s.chars().count() < t.col {
                s.push(' ');
            }
            s.push_str(&t.text);
        }
        Ok((s, start))
    }

    fn case_line(&mut self, toks: &[Tok]) -> Result<(), RuleError> {
        let first = &toks[0];
        let name = toks
            .get(1)
            .ok_or_else(|| self.e(first.col, "`case` needs a name"))?;
        if name.quoted
            || !name
                .text
                .chars()
                .all(|c| c.is_alphanumeric() || c == '_' || c == '.')
        {
            return Err(self.e(
                name.col,
                format!(
                    "'{}' is not a valid case name (letters, digits, _ and .)",
                    name.text
                ),
            ));
        }
        if self
            .file
            .passes
            .iter()
            .flat_map(|p| &p.cases)
            .any(|c| c.name == name.text)
        {
            return Err(self.e(name.col, format!("case '{}' defined twice", name.text)));
        }
        let mut case = Case {
            name: name.text.clone(),
            desc: String::new(),
            loc: self.loc(first.col),
            symmetry: None,
            keeps: None,
            pattern: None,
            branches: vec![],
        };
        let mut i = 2;
        while i < toks.len() {
            let t = &toks[i];
            if t.quoted {
                case.desc = t.text.clone();
                i += 1;
            } else if t.text == "symmetry" {
                let s = toks
                    .get(i + 1)
                    .ok_or_else(|| self.e(t.col, "`symmetry` needs a value"))?;
                let sym = parse_sym(&s.text)
                    .ok_or_else(|| self.e(s.col, format!("unknown symmetry '{}'", s.text)))?;
                self.check_sym_allowed(sym, s.col)?;
                case.symmetry = Some(sym);
                i += 2;
            } else if t.text == "keeps" {
                let mut v = Vec::new();
                i += 1;
                while i < toks.len() && !toks[i].quoted && toks[i].text != "symmetry" {
                    v.push(parse_inv(&toks[i]).map_err(|(c, m)| self.e(c, m))?);
                    i += 1;
                }
                case.keeps = Some(v);
            } else {
                return Err(self.e(t.col, format!("unexpected '{}' in case header (expected \"description\", symmetry S, keeps INV...)", t.text)));
            }
        }
        let p = self.pass_mut();
        p.cases.push(case);
        self.block = Block::Case(self.pass_mut().cases.len() - 1);
        Ok(())
    }

    fn pattern(&self, toks: &[Tok], when_col: usize) -> Result<Pattern, RuleError> {
        match self.file.family {
            FamilyKind::Bond => self.bond_pattern(toks, when_col).map(Pattern::Bond),
            FamilyKind::Support => self.support_pattern(toks, when_col).map(Pattern::Support),
            _ => self.node_pattern(toks).map(Pattern::Node),
        }
    }

    fn node_pattern(&self, toks: &[Tok]) -> Result<NodePattern, RuleError> {
        let mut p = NodePattern {
            care: 0,
            val: 0,
            ctx_care: 0,
            ctx_val: 0,
            movers: None,
            rest: None,
        };
        let mut star = false;
        let mut mentioned = 0u16;
        for t in toks {
            let s = t.text.as_str();
            if t.quoted {
                return Err(self.e(t.col, "unexpected string in pattern"));
            }
            if s == "*" {
                star = true;
                continue;
            }
            if s == "-" {
                continue;
            }
            for (key, slot) in [("movers", 0), ("rest", 1)] {
                if let Some(rest) = s.strip_prefix(key) {
                    let (cmp, num) = if let Some(n) = rest.strip_prefix(">=") {
                        (Cmp::Ge, n)
                    } else if let Some(n) = rest.strip_prefix("<=") {
                        (Cmp::Le, n)
                    } else if let Some(n) = rest.strip_prefix('=') {
                        (Cmp::Eq, n)
                    } else {
                        return Err(
                            self.e(t.col, format!("expected {key}=N, {key}>=N or {key}<=N"))
                        );
                    };
                    let n: u32 = num.parse().ok().filter(|n| *n <= 7).ok_or_else(|| {
                        self.e(t.col, format!("'{num}' is not a count from 0 to 7"))
                    })?;
                    if slot == 0 {
                        p.movers = Some((cmp, n));
                    } else {
                        p.rest = Some((cmp, n));
                    }
                }
            }
            if s.starts_with("movers") || s.starts_with("rest") {
                continue;
            }
            let (mode, body) = match s.as_bytes().first() {
                Some(b'!') => (0u8, &s[1..]),
                Some(b'?') => (2u8, &s[1..]),
                _ => (1u8, s),
            };
            if let Some(c) = parse_ctx_token(body) {
                if !self.file.context.contains(&c) {
                    return Err(self.e(
                        t.col,
                        format!("context '{body}' is not declared by this family's `context` line"),
                    ));
                }
                if mode != 2 {
                    p.ctx_care |= 1 << c;
                    if mode == 1 {
                        p.ctx_val |= 1 << c;
                    }
                }
                continue;
            }
            let slot = if body == "o" {
                6
            } else if let Some(d) = body.strip_prefix('r').and_then(dir_from_name) {
                7 + d
            } else if let Some(d) = dir_from_name(body) {
                d
            } else {
                return Err(self.e(
                    t.col,
                    format!("unknown token '{s}' in pattern (movers N NE SE S SW NW, centre o, half-bond rest rN…rNW, prefixes ! and ?, *, movers=N, rest=N, context)"),
                ));
            };
            if mentioned & (1 << slot) != 0 {
                return Err(self.e(t.col, format!("slot '{body}' mentioned twice")));
            }
            mentioned |= 1 << slot;
            match mode {
                0 => p.care |= 1 << slot,
                1 => {
                    p.care |= 1 << slot;
                    p.val |= 1 << slot;
                }
                _ => {}
            }
        }
        if !star {
            p.care |= !mentioned & 0x1fff;
        }
        Ok(p)
    }

    fn bond_pattern(&self, toks: &[Tok], when_col: usize) -> Result<BondPattern, RuleError> {
        let mut sides = Vec::new();
        let mut p = BondPattern {
            x: 0,
            y: 0,
            bx: None,
            by: None,
        };
        for t in toks {
            let s = t.text.as_str();
            let (neg, body) = s.strip_prefix('!').map_or((false, s), |b| (true, b));
            match body {
                "bulk(X)" => p.bx = Some(!neg),
                "bulk(Y)" => p.by = Some(!neg),
                _ if neg => {
                    return Err(self.e(
                        t.col,
                        format!(
                            "unknown condition '{s}' (known: bulk(X), bulk(Y), with optional !)"
                        ),
                    ));
                }
                _ => {
                    let mut m = 0u8;
                    for part in body.split(',') {
                        m |= match part {
                            "0" => 1 << SIDE_EMPTY,
                            "M" => 1 << SIDE_M,
                            "R" => 1 << SIDE_R,
                            "W" => 1 << SIDE_W,
                            "*" => 0xf,
                            _ => {
                                return Err(self.e(
                                    t.col,
                                    format!("unknown bond side '{part}' (known: 0 empty, M mover, R rest, W wall, *)"),
                                ));
                            }
                        };
                    }
                    sides.push((m, t.col));
                }
            }
        }
        if sides.len() != 2 {
            return Err(self.e(
                when_col,
                format!(
                    "a bond pattern names two sides, X then Y (found {})",
                    sides.len()
                ),
            ));
        }
        if sides[0].0 == 1 << SIDE_W {
            return Err(self.e(sides[0].1, "the wall is always written on the Y side"));
        }
        p.x = sides[0].0 & !(1 << SIDE_W);
        p.y = sides[1].0;
        Ok(p)
    }

    fn support_pattern(&self, toks: &[Tok], _when_col: usize) -> Result<SupportPattern, RuleError> {
        let mut p = SupportPattern {
            fluid: None,
            se: 0x3f,
            s: 0x3f,
            sw: 0x3f,
        };
        for t in toks {
            let s = t.text.as_str();
            match s {
                "undisturbed" => p.fluid = Some(false),
                "fluidized" => p.fluid = Some(true),
                _ => {
                    let Some((dir, classes)) = s.split_once('=') else {
                        return Err(self.e(t.col, format!("unknown token '{s}' (expected undisturbed, fluidized, SE=…, S=…, SW=…)")));
                    };
                    let mut m = 0u8;
                    for c in classes.split(',') {
                        m |= match c {
                            "none" => 1,
                            "solid" => 2,
                            "bulk" => 4,
                            "fbulk" => 8,
                            "perched" => 16,
                            "fperched" => 32,
                            "strong" => 2 | 4,
                            "firm" => 2 | 4 | 16,
                            "contact" => 2 | 4 | 8 | 16 | 32,
                            "*" => 0x3f,
                            _ => {
                                return Err(self.e(
                                    t.col + dir.len() + 1,
                                    format!("unknown class '{c}' (known: none, solid, bulk, fbulk, perched, fperched, strong, firm, contact, *)"),
                                ));
                            }
                        };
                    }
                    match dir {
                        "SE" => p.se = m,
                        "S" => p.s = m,
                        "SW" => p.sw = m,
                        _ => {
                            return Err(self.e(
                                t.col,
                                format!("support looks at SE, S and SW only, not '{dir}'"),
                            ));
                        }
                    }
                }
            }
        }
        Ok(p)
    }

    fn branch_line(&mut self, toks: &[Tok], arrow: usize) -> Result<(), RuleError> {
        let (text, col) = self.rejoin(&toks[..arrow], toks[arrow].col)?;
        let prob = parse_expr(&text, col, &self.lets).map_err(|(c, m)| self.e(c, m))?;
        let loc = self.loc(col);
        let rhs = &toks[arrow + 1..];
        if rhs.is_empty() {
            return Err(self.e(toks[arrow].col + 2, "outcome expected after '->'"));
        }
        match self.block {
            Block::Each(i) => {
                let (action, fluidize) = self.each_action(rhs)?;
                let b = EachBranch {
                    prob,
                    loc,
                    action,
                    fluidize,
                };
                self.pass_mut().eaches[i].branches.push(b);
            }
            Block::Case(_) | Block::Default => {
                let mut outcomes = Vec::new();
                for alt in rhs.split(|t| t.text == "|") {
                    let c = alt.first().map_or(toks[arrow].col + 2, |t| t.col);
                    if alt.is_empty() {
                        return Err(self.e(c, "empty outcome between '|'"));
                    }
                    outcomes.push((self.outcome(alt)?, self.loc(c)));
                }
                let b = Branch {
                    prob,
                    prob_text: text,
                    loc,
                    outcomes,
                };
                match self.block {
                    Block::Case(i) => self.pass_mut().cases[i].branches.push(b),
                    _ => {
                        if let Some((DefaultRule::Branches(v), _)) = &mut self.pass_mut().default {
                            v.push(b)
                        }
                    }
                }
            }
            Block::None => {
                return Err(self.e(
                    toks[0].col,
                    "branch line outside a case, each or default block",
                ));
            }
        }
        Ok(())
    }

    fn each_action(&self, rhs: &[Tok]) -> Result<(EachAction, bool), RuleError> {
        let mut fluidize = false;
        let mut action = None;
        let mut i = 0;
        while i < rhs.len() {
            let t = &rhs[i];
            match t.text.as_str() {
                "fluidize" => fluidize = true,
                "keep" | "stop" | "turn" if action.is_some() => {
                    return Err(self.e(t.col, "one action per branch"));
                }
                "keep" => action = Some(EachAction::Keep),
                "stop" => action = Some(EachAction::Stop),
                "turn" => {
                    let d = rhs
                        .get(i + 1)
                        .ok_or_else(|| self.e(t.col, "`turn` needs a direction"))?;
                    let dd = dir_from_name(&d.text)
                        .ok_or_else(|| self.e(d.col, format!("unknown direction '{}'", d.text)))?;
                    action = Some(EachAction::Turn(dd));
                    i += 1;
                }
                o => {
                    return Err(self.e(
                        t.col,
                        format!("unknown action '{o}' (known: keep, stop, turn DIR, fluidize)"),
                    ));
                }
            }
            i += 1;
        }
        let a = action
            .ok_or_else(|| self.e(rhs[0].col, "an action (keep, stop, turn DIR) is needed"))?;
        Ok((a, fluidize))
    }

    fn outcome(&self, alt: &[Tok]) -> Result<Outcome, RuleError> {
        match self.file.family {
            FamilyKind::Support => {
                if alt.len() != 1 {
                    return Err(self.e(
                        alt.get(1).map_or(alt[0].col, |t| t.col),
                        "a support outcome is one word: bulk, perched or loose",
                    ));
                }
                match alt[0].text.as_str() {
                    "bulk" => Ok(Outcome::Support(1)),
                    "perched" => Ok(Outcome::Support(2)),
                    "loose" => Ok(Outcome::Support(0)),
                    o => Err(self.e(
                        alt[0].col,
                        format!("unknown support outcome '{o}' (known: bulk, perched, loose)"),
                    )),
                }
            }
            FamilyKind::Bond => {
                let mut sides = Vec::new();
                let (mut fx, mut fy) = (false, false);
                for t in alt {
                    match t.text.as_str() {
                        "fluidize(X)" => fx = true,
                        "fluidize(Y)" => fy = true,
                        "0" => sides.push((SIDE_EMPTY, t.col)),
                        "A" => sides.push((SIDE_A, t.col)),
                        "R" => sides.push((SIDE_R, t.col)),
                        "W" => sides.push((SIDE_W, t.col)),
                        "same" => sides.push((255, t.col)),
                        o => {
                            return Err(self.e(
                                t.col,
                                format!("unknown bond outcome '{o}' (sides 0, A arriving mover, R rest, W wall; same; fluidize(X), fluidize(Y))"),
                            ));
                        }
                    }
                }
                if sides.len() == 1 && sides[0].0 == 255 {
                    return Ok(Outcome::Bond {
                        x: 255,
                        y: 255,
                        fx,
                        fy,
                    });
                }
                if sides.len() != 2 || sides.iter().any(|s| s.0 == 255) {
                    return Err(self.e(
                        alt[0].col,
                        "a bond outcome names two sides, X then Y (or `same`)",
                    ));
                }
                if sides[0].0 == SIDE_W {
                    return Err(self.e(sides[0].1, "the wall is always on the Y side"));
                }
                Ok(Outcome::Bond {
                    x: sides[0].0,
                    y: sides[1].0,
                    fx,
                    fy,
                })
            }
            _ => self.node_outcome(alt),
        }
    }

    fn node_outcome(&self, alt: &[Tok]) -> Result<Outcome, RuleError> {
        let mut fluidize = false;
        let toks: Vec<&Tok> = alt
            .iter()
            .filter(|t| {
                if t.text == "fluidize" {
                    fluidize = true;
                    false
                } else {
                    true
                }
            })
            .collect();
        let Some(head) = toks.first() else {
            return Ok(Outcome::Node {
                op: NodeOut::Same,
                fluidize,
            });
        };
        let op = match head.text.as_str() {
            "same" => {
                if let Some(t) = toks.get(1) {
                    return Err(self.e(t.col, format!("unexpected '{}' after `same`", t.text)));
                }
                NodeOut::Same
            }
            "stop" => {
                if toks.len() == 1 {
                    NodeOut::Stop(None)
                } else {
                    let mut m = 0u8;
                    for t in &toks[1..] {
                        let d = dir_from_name(&t.text).ok_or_else(|| {
                            self.e(t.col, format!("unknown direction '{}'", t.text))
                        })?;
                        m |= 1 << d;
                    }
                    NodeOut::Stop(Some(m))
                }
            }
            "derive" => {
                let k = toks
                    .get(1)
                    .ok_or_else(|| self.e(head.col, "`derive` needs elastic or inelastic"))?;
                let kind = match k.text.as_str() {
                    "elastic" => DeriveKind::Elastic,
                    "inelastic" => DeriveKind::Inelastic,
                    o => {
                        return Err(self.e(
                            k.col,
                            format!("unknown derivation '{o}' (known: elastic, inelastic)"),
                        ));
                    }
                };
                if let Some(t) = toks.get(2) {
                    return Err(self.e(t.col, format!("unexpected '{}'", t.text)));
                }
                NodeOut::Derive(kind)
            }
            "release" => {
                if toks.len() < 2 {
                    return Err(self.e(head.col, "`release` needs a direction"));
                }
                let mut mask = 0u8;
                for d in &toks[1..] {
                    let dd = dir_from_name(&d.text)
                        .ok_or_else(|| self.e(d.col, format!("unknown direction '{}'", d.text)))?;
                    if mask & (1 << dd) != 0 {
                        return Err(self.e(d.col, format!("'{}' listed twice", d.text)));
                    }
                    mask |= 1 << dd;
                }
                NodeOut::Release(mask)
            }
            _ => {
                let mut v = 0u16;
                for t in &toks {
                    let s = t.text.as_str();
                    let slot = if s == "-" {
                        continue;
                    } else if s == "o" {
                        6
                    } else if let Some(d) = s.strip_prefix('r').and_then(dir_from_name) {
                        7 + d
                    } else if let Some(d) = dir_from_name(s) {
                        d
                    } else {
                        return Err(self.e(
                            t.col,
                            format!("unknown outcome token '{s}' (a state, same, stop [DIRS], derive elastic|inelastic, release DIR; fluidize)"),
                        ));
                    };
                    if v & (1 << slot) != 0 {
                        return Err(self.e(t.col, format!("'{s}' listed twice")));
                    }
                    v |= 1 << slot;
                }
                NodeOut::Literal(v)
            }
        };
        Ok(Outcome::Node { op, fluidize })
    }
}

/// Parse a rule file from raw bytes. `path` is used in error messages.
pub fn parse_file(path: &str, bytes: &[u8]) -> Result<RuleFile, RuleError> {
    let mk = |line, col, msg: String| RuleError {
        path: path.to_string(),
        line,
        col,
        msg,
        source_line: String::new(),
    };
    if bytes.len() > MAX_FILE_BYTES {
        return Err(mk(
            1,
            1,
            format!(
                "file is {} bytes; rule files are limited to {} bytes",
                bytes.len(),
                MAX_FILE_BYTES
            ),
        ));
    }
    let text = match std::str::from_utf8(bytes) {
        Ok(t) => t,
        Err(e) => {
            let good = &bytes[..e.valid_up_to()];
            let line = good.iter().filter(|b| **b == b'\n').count() + 1;
            let last = good.iter().rposition(|b| *b == b'\n').map_or(0, |p| p + 1);
            let col = String::from_utf8_lossy(&good[last..]).chars().count() + 1;
            return Err(mk(
                line,
                col,
                format!(
                    "invalid UTF-8 (byte 0x{:02X}); rule files are UTF-8 text",
                    bytes[e.valid_up_to()]
                ),
            ));
        }
    };
    let lines: Vec<String> = text.lines().map(|l| l.to_string()).collect();
    let mut p = Parser {
        file: RuleFile {
            path: path.to_string(),
            family: FamilyKind::Collision,
            family_loc: Loc { line: 1, col: 1 },
            symmetry: SymSpec::D6,
            context: vec![],
            invariants: vec![],
            persist: None,
            memory: None,
            passes: vec![],
            lines: vec![],
        },
        lets: BTreeMap::new(),
        block: Block::None,
        seen_family: false,
        explicit_passes: false,
        line_no: 0,
    };
    p.file.lines = lines.clone();
    for (i, line) in lines.iter().enumerate() {
        p.line_no = i + 1;
        let n = line.chars().count();
        if n > MAX_LINE_CHARS {
            return Err(RuleError {
                path: path.into(),
                line: i + 1,
                col: MAX_LINE_CHARS + 1,
                msg: format!("line is {n} characters long; at most {MAX_LINE_CHARS} are allowed"),
                source_line: line.chars().take(120).collect(),
            });
        }
        let toks = tokenize(line).map_err(|(c, m)| RuleError {
            path: path.into(),
            line: i + 1,
            col: c,
            msg: m,
            source_line: line.clone(),
        })?;
        if toks.is_empty() {
            continue;
        }
        p.line(toks)?;
    }
    if !p.seen_family {
        return Err(mk(
            1,
            1,
            "empty rule file: expected `family NAME` as the first directive".into(),
        ));
    }
    Ok(p.file)
}
