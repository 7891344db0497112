//! `release D [D ...]` in the gravity family: one rest particle per listed direction.

mod common;
use common::gmlg;

fn rules_with(edit: &dyn Fn(String) -> String, name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("gmlg-release-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    let src = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("rules");
    for e in std::fs::read_dir(&src).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "rules") {
            let mut text = std::fs::read_to_string(&p).unwrap();
            if p.file_name().unwrap() == "gravity.rules" {
                text = edit(text);
            }
            std::fs::write(d.join(p.file_name().unwrap()), text).unwrap();
        }
    }
    d
}

#[test]
fn release_of_two_directions_sends_two_particles() {
    let d = rules_with(
        &|t| t.replace("-> release SE | release SW", "-> release SE SW"),
        "two",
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
    let d = rules_with(
        &|t| t.replace("-> release SE | release SW", "-> release SE SE"),
        "twice",
    );
    let (c, _, e) = gmlg(&["rules", "check", "--rules", d.to_str().unwrap()]);
    assert_ne!(c, 0);
    assert!(
        e.contains("gravity.rules:") && e.contains("'SE' listed twice"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&d);
}
