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
