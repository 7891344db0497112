//! `release D [D ...]` in the gravity family: one rest particle per listed direction.

mod common;
use common::{gmlg, rule_set};

#[test]
fn release_of_two_directions_sends_two_particles() {
    let d = rule_set(
        "release-two",
        &[("gravity.rules", "gravity-release-both.rules")],
    );
    let s = d.to_str().unwrap();
    let (c, out, e) = gmlg(&["rules", "check", "--rules", s]);
    assert_eq!(c, 0, "{e}{out}");
    // Two rest particles, neither lower diagonal supported, something below (context 2):
    // both leave in one update, one each way.
    let (c, out, e) = gmlg(&[
        "rules",
        "show",
        "o rN",
        "--family",
        "gravity",
        "--context",
        "2",
        "--rules",
        s,
    ]);
    assert_eq!(c, 0, "{e}");
    assert!(out.contains("case roll_two"), "{out}");
    assert!(out.contains("\nSE SW"), "{out}");
    // One rest particle: only one can go, either way with equal probability (no direction is
    // favoured by the order in which the directions are listed).
    let (c, out, e) = gmlg(&[
        "rules",
        "show",
        "o",
        "--family",
        "gravity",
        "--context",
        "2",
        "--rules",
        s,
    ]);
    assert_eq!(c, 0, "{e}");
    assert!(!out.contains("SE SW"), "{out}");
    assert!(out.contains("2 outcome(s), each p = 1/2*p_g"), "{out}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn release_refuses_a_repeated_direction() {
    let d = rule_set(
        "release-twice",
        &[("gravity.rules", "gravity-release-repeated.rules")],
    );
    let (c, _, e) = gmlg(&["rules", "check", "--rules", d.to_str().unwrap()]);
    assert_ne!(c, 0);
    assert!(
        e.contains("gravity.rules:") && e.contains("'SE' listed twice"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
