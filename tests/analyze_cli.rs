//! `gmlg analyze` end to end on small pile and silo runs, and its one-line errors.

use std::path::Path;

mod common;
use common::gmlg;
use common::scratch as tmp;

fn assert_png(p: &Path) {
    let img = image::open(p)
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .to_rgb8();
    assert!(img.width() >= 640 && img.height() >= 480, "{}", p.display());
    // Not a blank image: labels, axes and curves leave many non-white pixels.
    let dark = img
        .as_raw()
        .chunks(3)
        .filter(|px| px.iter().any(|&c| c < 128))
        .count();
    assert!(dark > 1000, "{}: {dark} dark pixels", p.display());
}

#[test]
fn analyze_piles_and_silos() {
    let t = tmp("run");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let mut dirs = vec![];
    for l in ["8", "12"] {
        let out = t.join(format!("pile{l}"));
        let (c, _, e) = gmlg(&[
            "pile",
            "--size",
            l,
            "--grains",
            "300",
            "--warmup",
            "50",
            "--quiet",
            "--force",
            "--out",
            &s(&out),
        ]);
        assert_eq!(c, 0, "{e}");
        dirs.push(s(&out));
    }
    for pmu in ["0.3", "0.7"] {
        let out = t.join(format!("silo{pmu}"));
        let (c, _, e) = gmlg(&[
            "silo",
            "--width",
            "10",
            "--grains",
            "200",
            "--pmu",
            pmu,
            "--quiet",
            "--force",
            "--out",
            &s(&out),
        ]);
        assert_eq!(c, 0, "{e}");
        dirs.push(s(&out));
    }
    let rep = t.join("report");
    let mut args = vec!["analyze".to_string()];
    args.extend(dirs);
    args.extend(["--out".into(), s(&rep), "--boot".into(), "20".into()]);
    let args: Vec<&str> = args.iter().map(|a| a.as_str()).collect();
    let (c, out, e) = gmlg(&args);
    assert_eq!(c, 0, "{e}");
    assert!(
        out.contains("2 pile runs in 2 groups, 2 silo runs"),
        "{out}"
    );
    for f in [
        "fig4_angle",
        "fig6_mass",
        "fig7_spectra",
        "fig8_lifetime",
        "fig9_droplets",
        "fig10_stretched",
        "fig12_dissipated",
    ] {
        assert_png(&rep.join(format!("{f}.png")));
    }
    for f in [
        "fig4_angle.csv",
        "fig6_mass.csv",
        "fig7_spectra.csv",
        "fig8_lifetime_density.csv",
        "fig9_droplets_density.csv",
        "fig12_dissipated.csv",
    ] {
        let text = std::fs::read_to_string(rep.join(f)).unwrap();
        assert!(text.lines().count() > 1, "{f} empty");
    }
    // Fig. 11 needs two p_mu at one size: skipped with a note, not an error.
    assert!(e.contains("fig11_friction skipped"), "{e}");
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("analysis.json")).unwrap()).unwrap();
    for k in [
        "inputs",
        "groups",
        "binning",
        "angles",
        "spectra",
        "lifetime",
        "droplets",
        "stretched_exponential",
        "dissipated",
        "figures",
        "notes",
    ] {
        assert!(j.get(k).is_some(), "analysis.json lacks {k}");
    }
    assert_eq!(j["groups"].as_array().unwrap().len(), 2);
    assert_eq!(j["angles"]["rows"].as_array().unwrap().len(), 2);
    assert!(j["figures"]["fig11_friction"]["skipped"].is_string());
    let spectra = j["spectra"]["per_size"].as_array().unwrap();
    assert_eq!(spectra.len(), 2);
    assert!(spectra[0]["peak"]["frequency"].as_f64().unwrap() > 0.0);
    for pl in j["lifetime"]["power_law"].as_array().unwrap() {
        assert!(
            pl.get("fit").is_some() || pl.get("skipped").is_some(),
            "{pl}"
        );
    }
    let coll = &j["lifetime"]["collapse"];
    assert!(
        coll.get("alpha").is_some() || coll.get("skipped").is_some(),
        "{coll}"
    );
    assert!(
        j["lifetime_from"]
            .as_str()
            .unwrap()
            .starts_with("injection"),
        "{}",
        j["lifetime_from"]
    );
    // The lifetime from the first disturbance: the same files, the other column, and a
    // density shifted to shorter T (the grain's free fall is left out).
    let rep2 = t.join("report_contact");
    let (c, _, e) = gmlg(&[
        "analyze",
        args[1],
        args[2],
        "--out",
        &s(&rep2),
        "--boot",
        "5",
        "--lifetime-from",
        "contact",
    ]);
    assert_eq!(c, 0, "{e}");
    let j2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep2.join("analysis.json")).unwrap())
            .unwrap();
    assert!(j2["lifetime_from"].as_str().unwrap().starts_with("contact"));
    assert_ne!(j2["lifetime"], j["lifetime"]);
    assert_eq!(j2["droplets"], j["droplets"]);
    // The avalanche picture: one row per group, its shares read back from grains.csv.
    assert_png(&rep.join("avalanche_picture.png"));
    let pic = j["avalanche_picture"]["per_group"].as_array().unwrap();
    assert_eq!(pic.len(), 2);
    for (g, dir) in pic.iter().zip(&args[1..3]) {
        let text = std::fs::read_to_string(Path::new(dir).join("grains.csv")).unwrap();
        let rows: Vec<Vec<i64>> = text
            .lines()
            .skip(1)
            .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
            .collect();
        let spill = rows.iter().filter(|r| r[3] > 0).count();
        assert_eq!(g["grains"], rows.len());
        assert_eq!(g["spilling"], spill);
        let single = rows.iter().filter(|r| r[3] == 0 && r[6] <= 1).count();
        let share = g["single_share"].as_f64().unwrap();
        assert!((share - single as f64 / rows.len() as f64).abs() < 1e-12);
    }
    // p(T) at the largest L and its parts: lone grains, several movers without outflow,
    // spilling events; bin by bin the parts add up to p(T) over all grains.
    let largest = pic
        .iter()
        .map(|g| g["size"].as_u64().unwrap())
        .max()
        .unwrap();
    let text = std::fs::read_to_string(rep.join("avalanche_lifetimes.csv")).unwrap();
    let mut bins: std::collections::BTreeMap<String, [(f64, u64); 4]> = Default::default();
    for l in text.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        assert_eq!(f[0].parse::<u64>().unwrap(), largest, "{l}");
        let k = ["all", "lone", "several", "spilling"]
            .iter()
            .position(|k| *k == f[2])
            .unwrap_or_else(|| panic!("unknown kind in {l}"));
        let e = bins.entry(f[4].to_string()).or_default();
        e[k] = (f[6].parse().unwrap(), f[7].parse().unwrap());
    }
    assert!(bins.len() >= 3, "{text}");
    let group = pic.iter().find(|g| g["size"] == largest).unwrap();
    let mut counted = 0;
    for (lo, [all, lone, several, spilling]) in &bins {
        let sum = lone.0 + several.0 + spilling.0;
        assert!(
            (sum - all.0).abs() <= 1e-9 * all.0,
            "bin {lo}: {sum} vs {}",
            all.0
        );
        assert_eq!(lone.1 + several.1 + spilling.1, all.1, "bin {lo}");
        counted += all.1;
    }
    assert_eq!(group["grains"], counted);
    // The same run named twice is counted once, with a note.
    let rep3 = t.join("report_twice");
    let (c, out, e) = gmlg(&["analyze", args[1], args[1], "--out", &s(&rep3)]);
    assert_eq!(c, 0, "{e}");
    assert!(out.contains("1 pile runs in 1 groups"), "{out}");
    assert!(e.contains("counted once"), "{e}");
    let _ = std::fs::remove_dir_all(&t);
}

#[test]
fn analyze_rejects_bad_input_in_one_line() {
    let t = tmp("bad");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let rep = s(&t.join("rep"));
    // A directory that is none of the three kinds.
    let empty = t.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let (c, _, e) = gmlg(&["analyze", &s(&empty), "--out", &rep]);
    assert_eq!(c, 2);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("neither a pile output"), "{e}");
    // A malformed grains.csv: file:line.
    let bad = t.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::write(
        bad.join("run.json"),
        r#"{"size": 8, "params": {"p_k": 0.5, "p_mu": 0.5, "p_g": 0.1}}"#,
    )
    .unwrap();
    std::fs::write(
        bad.join("grains.csv"),
        "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped\n0,10,5,0,3,100,2,0\n1,11,x,0,3,100,2,0\n",
    )
    .unwrap();
    let (c, _, e) = gmlg(&["analyze", &s(&bad), "--out", &rep]);
    assert_eq!(c, 2);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("grains.csv:3:"), "{e}");
    // A grains.csv from before the lifetime_contact column still reads; asking for that
    // column is a one-line error.
    let old = t.join("old");
    std::fs::create_dir_all(&old).unwrap();
    std::fs::copy(bad.join("run.json"), old.join("run.json")).unwrap();
    std::fs::write(
        old.join("grains.csv"),
        "grain,mass,lifetime,outflow,dissipated,potential,peak_movers,capped\n0,10,5,0,3,100,2,0\n1,11,6,1,3,100,2,0\n",
    )
    .unwrap();
    let (c, _, e) = gmlg(&["analyze", &s(&old), "--out", &rep]);
    assert_eq!(c, 0, "{e}");
    let (c, _, e) = gmlg(&[
        "analyze",
        &s(&old),
        "--out",
        &rep,
        "--lifetime-from",
        "contact",
    ]);
    assert_eq!(c, 2);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("no lifetime_contact column"), "{e}");
    let (c, _, e) = gmlg(&[
        "analyze",
        &s(&old),
        "--out",
        &rep,
        "--lifetime-from",
        "motion",
    ]);
    assert_eq!(c, 2);
    assert!(e.contains("no lifetime_motion column"), "{e}");
    // Not a directory at all.
    let (c, _, e) = gmlg(&["analyze", &s(&t.join("nope")), "--out", &rep]);
    assert_eq!(c, 2);
    assert!(e.contains("not a directory"), "{e}");
    let _ = std::fs::remove_dir_all(&t);
}

#[test]
fn analyze_reads_a_merged_sweep() {
    let t = tmp("sweep");
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let sw = s(&t.join("sw"));
    for a in [
        vec![
            "sweep", "plan", "--sizes", "8,12", "--pmu", "0.5,0.7", "--runs", "2", "--grains",
            "200", "--warmup", "50", "--out", &sw,
        ],
        vec!["sweep", "local", &sw, "--jobs", "2", "--quiet"],
        vec!["sweep", "merge", &sw],
    ] {
        let (c, _, e) = gmlg(&a);
        assert_eq!(c, 0, "{a:?}: {e}");
    }
    let rep = t.join("rep");
    let (c, out, e) = gmlg(&["analyze", &sw, "--out", &s(&rep), "--boot", "10"]);
    assert_eq!(c, 0, "{e}");
    assert!(out.contains("8 pile runs in 4 groups"), "{out}");
    assert_png(&rep.join("fig11_friction.png"));
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(rep.join("analysis.json")).unwrap()).unwrap();
    assert_eq!(j["friction"]["size"], 12);
    assert!(j["figures"]["fig4_angle"]["skipped"].is_string());
    let _ = std::fs::remove_dir_all(&t);
}
