#![no_main]
//! Fuzz the rule-file parser and expander: any input gives a table or a located error.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(f) = gmlg::ruleset::parse::parse_file("fuzz.rules", data) {
        let _ = gmlg::ruleset::expand::expand_family(&f, &mut gmlg::ruleset::expand::Encoder::new());
    }
});
