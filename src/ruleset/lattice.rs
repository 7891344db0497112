//! Directions, node slots and the integer quantities every conservation check uses
//! (MODEL.md §1–§2). Shared by `build.rs` and the library.

/// Direction names, index d = 0..5, clockwise from up (c0 up, c1 30°, c2 −30°, c3 down,
/// c4 210°, c5 150°).
pub const DIR_NAMES: [&str; 6] = ["N", "NE", "SE", "S", "SW", "NW"];

/// Exact integer velocity of direction d in units (√3/2, 1/2).
pub const VEL: [(i32, i32); 6] = [(0, 2), (1, 1), (1, -1), (0, -2), (-1, -1), (-1, 1)];

/// Bit of the centre rest particle in the node byte.
pub const CENTRE: u8 = 1 << 6;
/// Bit of the "fluidized during the last update" flag in the node byte.
pub const FLUID: u8 = 1 << 7;
/// Mask of the six mover bits.
pub const MOVERS: u8 = 0x3f;

/// Outcome code of a node rule: bits 0..6 node particles, bits 8..13 half-bond rests,
/// bit 16 "fluidize this node".
pub const OUT_FLUIDIZE: u32 = 1 << 16;

/// Opposite direction.
#[inline]
pub const fn opp(d: usize) -> usize {
    (d + 3) % 6
}

/// Parse a direction name (`N`, `NE`, … or `c0`…`c5`).
pub fn dir_from_name(s: &str) -> Option<usize> {
    if let Some(i) = DIR_NAMES.iter().position(|n| *n == s) {
        return Some(i);
    }
    let b = s.as_bytes();
    if b.len() == 2 && b[0] == b'c' && (b'0'..=b'5').contains(&b[1]) {
        return Some((b[1] - b'0') as usize);
    }
    None
}

/// A node's particle content: movers + centre (node byte bits 0..6) and half-bond rests.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct NodeState {
    /// Bits 0..5 movers, bit 6 centre rest particle.
    pub node: u8,
    /// Bits 0..5 rest particle on half-bond d.
    pub hb: u8,
}

impl NodeState {
    pub const fn new(node: u8, hb: u8) -> Self {
        NodeState {
            node: node & 0x7f,
            hb: hb & 0x3f,
        }
    }
    /// Table input index within one context: `hb * 128 + node`.
    #[inline]
    pub const fn index(self) -> usize {
        (self.hb as usize) * 128 + self.node as usize
    }
    pub const fn from_index(i: usize) -> Self {
        NodeState {
            node: (i % 128) as u8,
            hb: ((i / 128) % 64) as u8,
        }
    }
    #[inline]
    pub const fn movers(self) -> u8 {
        self.node & MOVERS
    }
    #[inline]
    pub const fn centre(self) -> bool {
        self.node & CENTRE != 0
    }
    pub const fn mass(self) -> u32 {
        (self.node & 0x7f).count_ones() + (self.hb & 0x3f).count_ones()
    }
    pub const fn kinetic(self) -> u32 {
        (self.node & MOVERS).count_ones()
    }
    pub const fn rest(self) -> u32 {
        (self.node & CENTRE).count_ones() + (self.hb & 0x3f).count_ones()
    }
    pub fn momentum(self) -> (i32, i32) {
        momentum_of(self.movers())
    }
    /// Valid "arrived" state (after propagation): a mover with velocity c_d came through
    /// half-bond d+3, which therefore holds no rest particle.
    pub fn valid_arrived(self) -> bool {
        (0..6).all(|d| self.node & (1 << d) == 0 || self.hb & (1 << opp(d)) == 0)
    }
    /// Valid "departing" state (after collision): a mover with velocity c_d leaves through
    /// half-bond d, which therefore holds no rest particle.
    pub fn valid_departing(self) -> bool {
        self.node & self.hb & MOVERS == 0
    }
    pub fn encode(self, fluidize: bool) -> u32 {
        self.node as u32 | (self.hb as u32) << 8 | if fluidize { OUT_FLUIDIZE } else { 0 }
    }
    pub fn decode(code: u32) -> (Self, bool) {
        (
            NodeState::new((code & 0x7f) as u8, ((code >> 8) & 0x3f) as u8),
            code & OUT_FLUIDIZE != 0,
        )
    }
    /// Readable notation: movers by name, `o` for the centre, `rD` for a rest on half-bond D,
    /// `-` for an empty node.
    pub fn notation(self) -> String {
        let mut parts: Vec<String> = Vec::new();
        for d in 0..6 {
            if self.node & (1 << d) != 0 {
                parts.push(DIR_NAMES[d].to_string());
            }
        }
        if self.centre() {
            parts.push("o".into());
        }
        for d in 0..6 {
            if self.hb & (1 << d) != 0 {
                parts.push(format!("r{}", DIR_NAMES[d]));
            }
        }
        if parts.is_empty() {
            "-".into()
        } else {
            parts.join(" ")
        }
    }
}

pub fn momentum_of(movers: u8) -> (i32, i32) {
    let mut p = (0, 0);
    for (d, v) in VEL.iter().enumerate() {
        if movers & (1 << d) != 0 {
            p.0 += v.0;
            p.1 += v.1;
        }
    }
    p
}

/// A symmetry of the hexagon acting on directions: d ↦ (sign·d + rot) mod 6.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sym {
    pub rot: u8,
    pub mirror: bool,
}

impl Sym {
    pub const ID: Sym = Sym {
        rot: 0,
        mirror: false,
    };
    /// The left-right mirror (about the vertical axis): N, S fixed; NE↔NW, SE↔SW.
    pub const MIRROR: Sym = Sym {
        rot: 0,
        mirror: true,
    };
    #[inline]
    pub fn dir(self, d: usize) -> usize {
        let d = if self.mirror { (6 - d) % 6 } else { d };
        (d + self.rot as usize) % 6
    }
    pub fn bits(self, b: u8) -> u8 {
        let mut o = 0;
        for d in 0..6 {
            if b & (1 << d) != 0 {
                o |= 1 << self.dir(d);
            }
        }
        o
    }
    /// The full dihedral group D6 (6 rotations × mirror).
    pub fn d6() -> Vec<Sym> {
        let mut v = Vec::new();
        for mirror in [false, true] {
            for rot in 0..6 {
                v.push(Sym { rot, mirror });
            }
        }
        v
    }
}

/// Context bits a node family may depend on, computed at run time from the lower neighbours
/// (MODEL.md §5.3): bit 0 the SE (c2) neighbour supports (solid or bulk), bit 1 the S (c3)
/// neighbour supports, bit 2 the SW (c4) neighbour supports, bit 3 the S neighbour is empty.
pub const CTX_NAMES: [&str; 4] = ["supported(SE)", "supported(S)", "supported(SW)", "empty(S)"];
pub const CTX_SUP_SE: u8 = 1;
pub const CTX_SUP_S: u8 = 2;
pub const CTX_SUP_SW: u8 = 4;
pub const CTX_EMPTY_S: u8 = 8;

/// Mirror image of a full context value (SE ↔ SW).
pub fn mirror_ctx(c: u8) -> u8 {
    (c & (CTX_SUP_S | CTX_EMPTY_S)) | ((c & CTX_SUP_SE) << 2) | ((c & CTX_SUP_SW) >> 2)
}

/// A context value that cannot occur: the S neighbour both supports and is empty.
pub fn ctx_possible(c: u8) -> bool {
    !(c & CTX_SUP_S != 0 && c & CTX_EMPTY_S != 0)
}

/// Neighbour classes seen by the support criterion: nothing, solid geometry, bulk, bulk that
/// was fluidized in the last update, perched (bulk resting on the node below and a single
/// diagonal), perched and fluidized.
pub const CLASS_NAMES: [&str; 6] = ["none", "solid", "bulk", "fbulk", "perched", "fperched"];
pub const N_CLASSES: usize = 6;
/// Every class (a support pattern's `*`): bit c for class c of `CLASS_NAMES`.
pub const ALL_CLASSES: u8 = (1 << N_CLASSES) - 1;

/// The named sets of classes a support pattern may use besides the single classes: `strong`
/// (solid geometry or bulk that is not perched), `firm` (strong or perched, undisturbed) and
/// `contact` (firm or fluidized: anything a grain rests on).
pub const CLASS_SETS: [(&str, &[&str]); 3] = [
    ("strong", &["solid", "bulk"]),
    ("firm", &["solid", "bulk", "perched"]),
    (
        "contact",
        &["solid", "bulk", "fbulk", "perched", "fperched"],
    ),
];

/// The class mask (bit c for class c of `CLASS_NAMES`) a support pattern's word names: a class,
/// a set of `CLASS_SETS`, or `*`.
pub fn class_mask(word: &str) -> Option<u8> {
    let one = |c: &str| CLASS_NAMES.iter().position(|&n| n == c).map(|i| 1u8 << i);
    if word == "*" {
        return Some(ALL_CLASSES);
    }
    one(word).or_else(|| {
        let (_, members) = CLASS_SETS.iter().find(|(n, _)| *n == word)?;
        members
            .iter()
            .map(|&c| one(c))
            .try_fold(0, |m, b| Some(m | b?))
    })
}

/// Every word `class_mask` knows, for error messages.
pub fn class_words() -> String {
    let sets = CLASS_SETS.iter().map(|(n, _)| *n);
    CLASS_NAMES
        .iter()
        .copied()
        .chain(sets)
        .chain(["*"])
        .collect::<Vec<_>>()
        .join(", ")
}

/// Support outcomes: 0 loose, 1 bulk, 2 perched (bulk too, but seen as `perched` from above).
pub const SUPPORT_OUT_NAMES: [&str; 3] = ["loose", "bulk", "perched"];

/// The support outcome code of a name of `SUPPORT_OUT_NAMES`.
pub fn support_out_code(name: &str) -> Option<u8> {
    SUPPORT_OUT_NAMES
        .iter()
        .position(|&n| n == name)
        .map(|i| i as u8)
}

/// Support table input: bit 0 = own fluidized flag, bits 1..3 class of SE (c2),
/// bits 4..6 class of S (c3), bits 7..9 class of SW (c4).
pub fn support_index(fluid: bool, se: u8, s: u8, sw: u8) -> usize {
    (fluid as usize) | (se as usize) << 1 | (s as usize) << 4 | (sw as usize) << 7
}
/// Inverse of `support_index`: (fluid, se, s, sw); `None` for unused indices.
pub fn support_from_index(i: usize) -> Option<(bool, u8, u8, u8)> {
    let (se, s, sw) = ((i >> 1) & 7, (i >> 4) & 7, (i >> 7) & 7);
    if se >= N_CLASSES || s >= N_CLASSES || sw >= N_CLASSES {
        return None;
    }
    Some((i & 1 == 1, se as u8, s as u8, sw as u8))
}

/// Bond sides: the input side of X is 0 (empty), M (mover heading along the bond) or R
/// (rest particle on the half-bond); Y may also be W (solid). Output sides are 0, R, or
/// A (a mover arriving into that side's node).
pub const BOND_IN_NAMES: [&str; 4] = ["0", "M", "R", "W"];
pub const BOND_OUT_NAMES: [&str; 4] = ["0", "A", "R", "W"];
pub const SIDE_EMPTY: u8 = 0;
pub const SIDE_M: u8 = 1;
pub const SIDE_R: u8 = 2;
pub const SIDE_W: u8 = 3;
pub const SIDE_A: u8 = 1;

/// Node kinds a bond sees at each end, from the support sweep: 0 not bulk, 1 bulk, 2 perched
/// (bulk resting on the node below and a single lower diagonal). `bulk(X)` is kind ≥ 1.
pub const BOND_KIND_NAMES: [&str; 3] = ["loose", "bulk", "perched"];
pub const N_BOND_KINDS: usize = 3;
pub const KIND_LOOSE: u8 = 0;
pub const KIND_BULK: u8 = 1;
pub const KIND_PERCHED: u8 = 2;
/// Every kind (a bond pattern that tests neither end): bit k for kind k of `BOND_KIND_NAMES`.
pub const ALL_BOND_KINDS: u8 = (1 << N_BOND_KINDS) - 1;
/// The kinds `bulk(X)` allows (a perched node is bulk) and those `perched(X)` allows.
pub const BULK_KINDS: u8 = (1 << KIND_BULK) | (1 << KIND_PERCHED);
pub const PERCHED_KINDS: u8 = 1 << KIND_PERCHED;

/// Bond table input index: X side (0..3, never W), Y side (0..4), the kinds of X and Y
/// (0..3 each, `BOND_KIND_NAMES`).
#[inline]
pub fn bond_index(x: u8, y: u8, kx: u8, ky: u8) -> usize {
    x as usize + 3 * (y as usize) + 12 * (kx as usize) + 36 * (ky as usize)
}
pub const BOND_INPUTS: usize = 108;
/// Inverse of `bond_index`: (X side, Y side, kind of X, kind of Y).
pub fn bond_from_index(i: usize) -> (u8, u8, u8, u8) {
    (
        (i % 3) as u8,
        ((i / 3) % 4) as u8,
        ((i / 12) % 3) as u8,
        ((i / 36) % 3) as u8,
    )
}
/// Bond outcome code: bits 0..1 X side, bits 2..3 Y side, bit 4 fluidize X, bit 5 fluidize Y.
pub fn bond_out(x: u8, y: u8, fx: bool, fy: bool) -> u32 {
    x as u32 | (y as u32) << 2 | (fx as u32) << 4 | (fy as u32) << 5
}

/// Table input size of node families, per context.
pub const NODE_INPUTS: usize = 64 * 128;
pub const SUPPORT_INPUTS: usize = 1024;

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn momentum_sums_to_zero() {
        assert_eq!(momentum_of(0x3f), (0, 0));
        assert_eq!(momentum_of(0b1001), (0, 0));
    }
    #[test]
    fn mirror_fixes_vertical() {
        let m = Sym::MIRROR;
        assert_eq!(m.dir(0), 0);
        assert_eq!(m.dir(3), 3);
        assert_eq!(m.dir(1), 5);
        assert_eq!(m.dir(2), 4);
        for s in Sym::d6() {
            for d in 0..6 {
                let (a, b) = VEL[d];
                let (c, e) = VEL[s.dir(d)];
                assert_eq!(a * a * 3 + b * b, c * c * 3 + e * e);
            }
        }
    }
    #[test]
    fn every_class_word_names_the_classes_of_its_name_and_nothing_else() {
        for (i, c) in CLASS_NAMES.iter().enumerate() {
            assert_eq!(class_mask(c), Some(1 << i));
        }
        assert_eq!(class_mask("*"), Some(ALL_CLASSES));
        // The sets, by class name (the masks the support rules were written against).
        assert_eq!(class_mask("strong"), Some(0b000110));
        assert_eq!(class_mask("firm"), Some(0b010110));
        assert_eq!(class_mask("contact"), Some(0b111110));
        assert_eq!(class_mask("loose"), None);
        assert_eq!(class_mask(""), None);
        // The error message lists exactly the accepted words.
        for w in class_words().split(", ") {
            assert!(class_mask(w).is_some(), "{w}");
        }
        assert_eq!(
            class_words().split(", ").count(),
            N_CLASSES + CLASS_SETS.len() + 1
        );
    }
    #[test]
    fn support_outcome_codes_are_the_positions_of_their_names() {
        for (i, n) in SUPPORT_OUT_NAMES.iter().enumerate() {
            assert_eq!(support_out_code(n), Some(i as u8));
        }
        assert_eq!(support_out_code("fbulk"), None);
        assert_eq!(BULK_KINDS, 0b110);
        assert_eq!(PERCHED_KINDS, 0b100);
        assert_eq!(BOND_KIND_NAMES[KIND_LOOSE as usize], "loose");
        assert_eq!(BOND_KIND_NAMES[KIND_BULK as usize], "bulk");
        assert_eq!(BOND_KIND_NAMES[KIND_PERCHED as usize], "perched");
    }
}
