//! Random mutations of the valid rule files never panic the rule compiler: every outcome is
//! either a valid table or a located error.

use gmlg::ruleset::expand::{Encoder, expand_family};
use gmlg::ruleset::parse::parse_file;
use proptest::prelude::*;

const FILES: [&str; 5] = ["collision", "friction", "gravity", "bond", "support"];
const PIECES: &[&str] = &[
    " ",
    "\n",
    "#",
    "\"",
    "->",
    "|",
    "*",
    "?",
    "!",
    "(",
    ")",
    "/",
    "^",
    "-",
    "+",
    "0",
    "1",
    "0.5",
    "p_k",
    "p_mu",
    "p_g",
    "N",
    "S",
    "NE",
    "rNE",
    "o",
    "when",
    "case x",
    "default",
    "each",
    "pass p",
    "stop",
    "same",
    "derive elastic",
    "release S",
    "fluidize",
    "movers=",
    "rest>=",
    "bulk",
    "perched",
    "SE=",
    "firm",
    "M",
    "R",
    "W",
    "A",
    "symmetry",
    "mirror",
    "D6",
    "swap",
    "let q =",
    "persist",
    "context",
    "empty(S)",
    "keeps",
    "\u{00e9}",
    "\t",
];

fn source(name: &str) -> String {
    std::fs::read_to_string(format!("rules/{name}.rules")).unwrap()
}

#[derive(Debug, Clone)]
enum Edit {
    Delete(usize, usize),
    Insert(usize, usize),
    Replace(usize, usize, usize),
    Byte(usize, u8),
}

fn apply(src: &str, edits: &[Edit]) -> Vec<u8> {
    let mut b = src.as_bytes().to_vec();
    for e in edits {
        let n = b.len().max(1);
        match *e {
            Edit::Delete(at, len) => {
                let at = at % n;
                let end = (at + len % 40).min(b.len());
                b.drain(at.min(b.len())..end);
            }
            Edit::Insert(at, p) => {
                let at = (at % n).min(b.len());
                let piece = PIECES[p % PIECES.len()].as_bytes();
                b.splice(at..at, piece.iter().copied());
            }
            Edit::Replace(at, len, p) => {
                let at = (at % n).min(b.len());
                let end = (at + len % 8).min(b.len());
                b.splice(at..end, PIECES[p % PIECES.len()].bytes());
            }
            Edit::Byte(at, v) => {
                if !b.is_empty() {
                    let at = at % b.len();
                    b[at] = v;
                }
            }
        }
    }
    b
}

fn edit() -> impl Strategy<Value = Edit> {
    prop_oneof![
        (any::<usize>(), any::<usize>()).prop_map(|(a, l)| Edit::Delete(a, l)),
        (any::<usize>(), any::<usize>()).prop_map(|(a, p)| Edit::Insert(a, p)),
        (any::<usize>(), any::<usize>(), any::<usize>())
            .prop_map(|(a, l, p)| Edit::Replace(a, l, p)),
        (any::<usize>(), any::<u8>()).prop_map(|(a, v)| Edit::Byte(a, v)),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]
    #[test]
    fn mutated_rule_files_never_panic(file in 0usize..5, edits in prop::collection::vec(edit(), 1..6)) {
        let name = FILES[file];
        let bytes = apply(&source(name), &edits);
        let path = format!("rules/{name}.rules");
        match parse_file(&path, &bytes) {
            Err(e) => {
                prop_assert!(e.line >= 1 && e.col >= 1, "{e}");
                prop_assert!(e.to_string().starts_with(&path));
            }
            Ok(f) => {
                if let Err(e) = expand_family(&f, &mut Encoder::new()) {
                    prop_assert!(e.line >= 1, "{e}");
                }
            }
        }
    }
}
