//! Broken rule files: each states on its first line (`# expect: LINE:COL: MESSAGE`) the
//! exact error the rule compiler (the code build.rs runs) must give.

use gmlg::ruleset::expand::{Encoder, expand_family};
use gmlg::ruleset::parse::parse_file;
use std::path::Path;

fn first_error(path: &str, bytes: &[u8]) -> Option<String> {
    match parse_file(path, bytes) {
        Err(e) => Some(e.to_string()),
        Ok(f) => expand_family(&f, &mut Encoder::new())
            .err()
            .map(|e| e.to_string()),
    }
}

#[test]
fn every_broken_file_gives_its_exact_error() {
    let dir = Path::new("tests/broken");
    let mut n = 0;
    let mut failures = Vec::new();
    let mut names: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    names.sort();
    for p in names {
        if p.extension().and_then(|e| e.to_str()) != Some("rules") {
            continue;
        }
        let bytes = std::fs::read(&p).unwrap();
        let shown = p.display().to_string();
        let text = String::from_utf8_lossy(&bytes);
        let expect = text
            .lines()
            .next()
            .and_then(|l| l.strip_prefix("# expect: "))
            .unwrap_or_else(|| panic!("{shown}: first line must be `# expect: LINE:COL: MESSAGE`"));
        let want = format!("{shown}:{expect}");
        match first_error(&shown, &bytes) {
            Some(got) if got == want => {}
            got => failures.push(format!("{shown}\n  want {want}\n  got  {got:?}")),
        }
        n += 1;
    }
    assert!(n >= 10, "only {n} broken files");
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn a_10_mb_file_is_refused_at_once() {
    let big = vec![b'#'; 10 << 20];
    let e = first_error("big.rules", &big).expect("an error");
    assert_eq!(
        e,
        format!(
            "big.rules:1:1: file is {} bytes; rule files are limited to 1048576 bytes",
            10 << 20
        )
    );
}

#[test]
fn deeply_nested_and_long_inputs_are_errors_not_panics() {
    let mut s = String::from("family collision\ncase a\n  when N S\n  ");
    s.push_str(&"(".repeat(900));
    s.push_str("p_k -> same\n");
    let e = first_error("deep.rules", s.as_bytes()).unwrap();
    assert!(e.starts_with("deep.rules:4:"), "{e}");
    // Many lines of many tokens, under the size limit: parsed in bounded time.
    let mut t = String::from("family collision\n");
    for i in 0..20000 {
        t.push_str(&format!("let x{i} = 1/2\n"));
    }
    t.push_str("default same\n");
    let e = first_error("many.rules", t.as_bytes()).unwrap();
    assert!(e.contains("a mover may not leave"), "{e}");
}
