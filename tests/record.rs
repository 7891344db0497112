//! Recording and replay: MCAP round trip against the simulation, selection, exact replay
//! from key frames, refusals, damaged files, the committed sample, PNG pixels, Rerun decoding.

use gmlg::error::RecordingProblem;
use gmlg::experiments::pile::{Pile, PileConfig};
use gmlg::record::mcap_out::{McapSink, StateMsg, TOPIC_EVENTS, TOPIC_METRICS, TOPIC_STATE};
use gmlg::record::observer::Observer;
use gmlg::record::png_out::PngSink;
use gmlg::record::render::{RIM_COLOUR, RenderOptions, SOLID_COLOUR, node_colour, render_state};
use gmlg::record::replay::{ReplayOptions, check_replayable, read, replay};
use gmlg::record::{Event, Meta, Recorder, Selection, Sink, Snapshot};
use gmlg::{GmlgError, Params, Rules, StepStats, World};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

fn rules() -> Rules {
    Rules::builtin(Params {
        p_k: 0.5,
        p_mu: 0.34,
        p_g: 0.1,
    })
    .unwrap()
}

/// Remembers the state before every update, to compare recordings with.
#[derive(Default)]
struct Capture {
    before: BTreeMap<u64, Snapshot>,
    hashes: BTreeMap<u64, u64>,
}
impl Observer for Capture {
    fn before_step(&mut self, w: &World) {
        self.before.insert(w.update, Snapshot::of(w));
    }
    fn after_step(&mut self, w: &World, _st: &StepStats) {
        self.hashes.insert(w.update, w.state_hash());
    }
}

/// Both observers see everything.
struct Both<'a>(&'a mut dyn Observer, &'a mut dyn Observer);
impl Observer for Both<'_> {
    fn grain_start(&mut self, g: u64, key: bool) {
        self.0.grain_start(g, key);
        self.1.grain_start(g, key);
    }
    fn injected(&mut self, w: &World, i: usize, j: usize) {
        self.0.injected(w, i, j);
        self.1.injected(w, i, j);
    }
    fn before_step(&mut self, w: &World) {
        self.0.before_step(w);
        self.1.before_step(w);
    }
    fn after_step(&mut self, w: &World, st: &StepStats) {
        self.0.after_step(w, st);
        self.1.after_step(w, st);
    }
    fn grain_end(&mut self, w: &World, r: &gmlg::io::grains::GrainRecord) {
        self.0.grain_end(w, r);
        self.1.grain_end(w, r);
    }
}

struct Made {
    path: PathBuf,
    capture: Capture,
    lifetimes: Vec<u64>,
}

/// A pile of size 12 warmed with 150 grains, then `grains` recorded ones.
fn record_pile(dir: &Path, name: &str, sel: Selection, grains: u64) -> Made {
    let r = rules();
    let mut p = Pile::new(PileConfig::new(12, 5)).unwrap();
    for _ in 0..150 {
        p.drop_grain(&r).unwrap();
    }
    let path = dir.join(name);
    let meta = Meta::new(
        "pile",
        &r,
        None,
        5,
        (&p.world, p.stepper.active_region),
        sel.clone(),
        serde_json::to_value(&p.cfg).unwrap(),
    );
    let sink = McapSink::create(&path, &meta, sel.every, RenderOptions::default()).unwrap();
    let mut rec = Recorder::new(vec![Box::new(sink)], sel, &r, 5, p.stepper.active_region);
    let mut cap = Capture::default();
    let mut lifetimes = vec![];
    for g in 0..grains {
        let out = p
            .drop_grain_observed(&r, g, &mut Both(&mut rec, &mut cap))
            .unwrap();
        assert_eq!(out.grain, g);
        lifetimes.push(out.lifetime);
    }
    rec.finish().unwrap();
    Made {
        path,
        capture: cap,
        lifetimes,
    }
}

#[test]
fn mcap_round_trip_matches_every_simulated_state() {
    let d = tmp("roundtrip");
    let m = record_pile(&d, "all.mcap", Selection::default(), 25);
    // Read it back with the mcap crate's own reader.
    let bytes = std::fs::read(&m.path).unwrap();
    let mut per_topic: BTreeMap<String, u64> = BTreeMap::new();
    let mut compared = 0;
    let mut metrics_checked = 0;
    for msg in mcap::MessageStream::new(&bytes).unwrap() {
        let msg = msg.unwrap();
        *per_topic.entry(msg.channel.topic.clone()).or_default() += 1;
        match msg.channel.topic.as_str() {
            TOPIC_STATE => {
                let s: StateMsg = serde_json::from_slice(&msg.data).unwrap();
                let want = &m.capture.before[&s.update];
                use base64::Engine as _;
                let b = base64::engine::general_purpose::STANDARD;
                assert_eq!(b.decode(&s.node).unwrap(), want.node, "update {}", s.update);
                assert_eq!(b.decode(&s.hb).unwrap(), want.hb, "update {}", s.update);
                assert_eq!(s.hash, format!("{:016x}", want.hash()));
                assert_eq!(msg.channel.schema.as_ref().unwrap().name, "gmlg.State");
                compared += 1;
            }
            TOPIC_METRICS => {
                let x: gmlg::record::Metrics = serde_json::from_slice(&msg.data).unwrap();
                assert_eq!(x.hash, format!("{:016x}", m.capture.hashes[&x.update]));
                metrics_checked += 1;
            }
            "/lattice/image" => {
                let v: serde_json::Value = serde_json::from_slice(&msg.data).unwrap();
                let schema = msg.channel.schema.as_ref().unwrap();
                assert_eq!(schema.name, "foxglove.RawImage");
                assert_eq!(schema.encoding, "jsonschema");
                assert_eq!(msg.channel.message_encoding, "json");
                assert_eq!(v["encoding"], "rgb8");
                use base64::Engine as _;
                let data = base64::engine::general_purpose::STANDARD
                    .decode(v["data"].as_str().unwrap())
                    .unwrap();
                let (w, h) = (v["width"].as_u64().unwrap(), v["height"].as_u64().unwrap());
                assert_eq!(data.len() as u64, w * h * 3);
                assert_eq!(v["step"].as_u64().unwrap(), w * 3);
            }
            _ => {}
        }
    }
    let updates: u64 = m.lifetimes.iter().sum();
    // Every update of every grain: one state frame and one metrics message.
    assert_eq!(compared, updates);
    assert_eq!(metrics_checked, updates);
    assert_eq!(per_topic["/lattice/image"], updates);
    // Two events per grain: injected and avalanche ended.
    assert_eq!(per_topic[TOPIC_EVENTS], 2 * 25);
    // Metadata is there and says what made it.
    let rec = read(&m.path, false).unwrap();
    assert_eq!(rec.meta.experiment, "pile");
    assert_eq!(rec.meta.seed, 5);
    assert_eq!(rec.meta.gmlg_version, gmlg::VERSION);
    assert_eq!(
        rec.meta.rules_hash,
        format!("{:016x}", rules().set.rules_hash())
    );
    assert_eq!(rec.grains(), (0..25).collect::<Vec<_>>());
}

/// Frames as (update, node bytes, half-bond bytes).
type Shared = std::sync::Arc<std::sync::Mutex<Vec<(u64, Vec<u8>, Vec<u8>)>>>;

/// A sink that keeps the frames it is given.
#[derive(Default)]
struct Keep {
    frames: Shared,
}
impl Sink for Keep {
    fn every(&self) -> u64 {
        1
    }
    fn frame(&mut self, f: &gmlg::record::Frame) -> Result<(), GmlgError> {
        self.frames
            .lock()
            .unwrap()
            .push((f.snap.update, f.snap.node.clone(), f.snap.hb.clone()));
        Ok(())
    }
    fn finish(&mut self) -> Result<String, GmlgError> {
        Ok(String::new())
    }
}

#[test]
fn exact_replay_from_key_frames_reproduces_every_state() {
    let d = tmp("keyframes");
    let sel = Selection {
        every: 1_000_000,
        ..Selection::default()
    };
    let m = record_pile(&d, "keys.mcap", sel, 20);
    let rec = read(&m.path, false).unwrap();
    // Key frames only: one per grain.
    assert_eq!(rec.states.len(), 20);
    assert!(rec.keyframes_only());
    let keep = Keep::default();
    let frames = keep.frames.clone();
    let mut sinks: Vec<Box<dyn Sink>> = vec![Box::new(keep)];
    let opts = ReplayOptions {
        grain: None,
        verify: true,
    };
    let sum = replay(&m.path, &rec, &rules(), &opts, &mut sinks, &|_, _| {}).unwrap();
    let updates: u64 = m.lifetimes.iter().sum();
    assert_eq!(sum.hashes_matched, updates);
    assert_eq!(sum.simulated, updates);
    // The key frames after the first are reached by re-simulation and match byte for byte.
    assert_eq!(sum.states_matched, 19);
    // Every state the simulation had before an update, in order, came out of the replay.
    let got = frames.lock().unwrap();
    let mut n = 0;
    for (u, node, hb) in got.iter() {
        if let Some(want) = m.capture.before.get(u) {
            assert_eq!(&want.node, node, "update {u}");
            assert_eq!(&want.hb, hb, "update {u}");
            n += 1;
        }
    }
    assert_eq!(n, updates);

    // One grain only.
    let keep = Keep::default();
    let frames = keep.frames.clone();
    let mut sinks: Vec<Box<dyn Sink>> = vec![Box::new(keep)];
    let sum = replay(
        &m.path,
        &rec,
        &rules(),
        &ReplayOptions {
            grain: Some(7),
            verify: true,
        },
        &mut sinks,
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(sum.stretches, 1);
    assert_eq!(sum.hashes_matched, m.lifetimes[7]);
    assert_eq!(frames.lock().unwrap().len() as u64, m.lifetimes[7] + 1);

    // A grain that is not there.
    let e = replay(
        &m.path,
        &rec,
        &rules(),
        &ReplayOptions {
            grain: Some(999),
            verify: true,
        },
        &mut [],
        &|_, _| {},
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("grain 999 is not in this recording"), "{e}");
}

#[test]
fn replay_refuses_other_rules_and_parameters() {
    let d = tmp("refuse");
    let m = record_pile(&d, "r.mcap", Selection::default(), 3);
    let rec = read(&m.path, false).unwrap();
    // Other parameters.
    let other = Rules::builtin(Params {
        p_k: 0.5,
        p_mu: 0.9,
        p_g: 0.1,
    })
    .unwrap();
    let e = check_replayable(&rec, &other).unwrap_err().to_string();
    assert!(e.contains("p_mu=0.34") && e.contains("p_mu=0.9"), "{e}");
    // Another rule set: the built-in rules with one extra comment line hash differently.
    let rdir = d.join("rules");
    std::fs::create_dir_all(&rdir).unwrap();
    for f in std::fs::read_dir(concat!(env!("CARGO_MANIFEST_DIR"), "/rules")).unwrap() {
        let f = f.unwrap().path();
        if f.extension().and_then(|e| e.to_str()) == Some("rules") {
            let mut t = std::fs::read_to_string(&f).unwrap();
            if f.file_name().unwrap() == "gravity.rules" {
                t.push_str("\n# edited\n");
            }
            std::fs::write(rdir.join(f.file_name().unwrap()), t).unwrap();
        }
    }
    let edited = Rules::from_dir(&rdir, rec.meta.params).unwrap();
    let e = replay(
        &m.path,
        &rec,
        &edited,
        &ReplayOptions {
            grain: None,
            verify: true,
        },
        &mut [],
        &|_, _| {},
    )
    .unwrap_err();
    assert!(
        matches!(
            e.kind(),
            gmlg::ErrorKind::Recording {
                problem: RecordingProblem::OtherRules { .. },
                ..
            }
        ),
        "{e}"
    );
    // Without verification the recorded frames still render.
    let keep = Keep::default();
    let frames = keep.frames.clone();
    let mut sinks: Vec<Box<dyn Sink>> = vec![Box::new(keep)];
    replay(
        &m.path,
        &rec,
        &edited,
        &ReplayOptions {
            grain: None,
            verify: false,
        },
        &mut sinks,
        &|_, _| {},
    )
    .unwrap();
    assert_eq!(frames.lock().unwrap().len(), rec.states.len());
}

#[test]
fn min_lifetime_keeps_only_long_avalanches_from_their_start() {
    let d = tmp("minlife");
    let all = record_pile(&d, "all.mcap", Selection::default(), 40);
    let mut sorted = all.lifetimes.clone();
    sorted.sort_unstable();
    let t = sorted[sorted.len() / 2] + 1; // about half the grains are shorter
    let m = record_pile(
        &d,
        "long.mcap",
        Selection {
            min_lifetime: Some(t),
            ..Selection::default()
        },
        40,
    );
    assert_eq!(m.lifetimes, all.lifetimes, "recording changed the run");
    let rec = read(&m.path, false).unwrap();
    let want: Vec<u64> = (0..40).filter(|&g| m.lifetimes[g as usize] >= t).collect();
    assert!(!want.is_empty() && want.len() < 40);
    assert_eq!(rec.grains(), want);
    for e in &rec.events {
        if let Event::AvalancheEnded { lifetime, .. } = e {
            assert!(*lifetime >= t);
        }
    }
    // Each kept grain starts with its key frame at its injection and has all its updates.
    for g in &want {
        let key = rec
            .states
            .iter()
            .find(|s| s.0.grain == Some(*g))
            .expect("key frame");
        assert!(key.0.key);
        let inj = rec
            .events
            .iter()
            .find(|e| matches!(e, Event::GrainInjected { grain: Some(x), .. } if x == g))
            .expect("injection event");
        assert_eq!(inj.update(), key.1.update);
        let n = rec.metrics.iter().filter(|x| x.grain == Some(*g)).count() as u64;
        assert_eq!(n, m.lifetimes[*g as usize]);
    }
    // And a grain range.
    let r = record_pile(
        &d,
        "range.mcap",
        Selection {
            grains: Some((10, 13)),
            ..Selection::default()
        },
        20,
    );
    assert_eq!(read(&r.path, false).unwrap().grains(), vec![10, 11, 12]);
}

fn expect_err(path: &Path, allow: bool) -> String {
    match read(path, allow) {
        Ok(_) => panic!("{} was accepted", path.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn damaged_and_foreign_files_give_clear_errors_never_panics() {
    let d = tmp("damaged");
    let m = record_pile(&d, "good.mcap", Selection::default(), 6);
    let good = std::fs::read(&m.path).unwrap();
    // Truncated: an error that says so, and --allow-truncated keeps what is readable.
    let cut = d.join("cut.mcap");
    std::fs::write(&cut, &good[..good.len() * 2 / 3]).unwrap();
    let e = expect_err(&cut, false);
    assert!(e.contains("cut short"), "{e}");
    assert!(matches!(
        read(&cut, false).unwrap_err().kind(),
        gmlg::ErrorKind::Recording {
            problem: RecordingProblem::Truncated(_),
            ..
        }
    ));
    // The command line says what to do about it (a damaged file is bad input: exit code 2).
    let (c, _, err) = common::gmlg(&["replay", cut.to_str().unwrap()]);
    assert_eq!(c, 2);
    assert!(err.contains("--allow-truncated"), "{err}");
    let part = read(&cut, true).unwrap();
    assert!(part.truncated.is_some());
    assert_eq!(part.meta.experiment, "pile");
    // Not MCAP at all.
    let junk = d.join("junk.mcap");
    std::fs::write(&junk, b"this is not a recording at all, just text\n").unwrap();
    assert!(expect_err(&junk, false).contains("not an MCAP file"));
    let empty = d.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    assert!(expect_err(&empty, true).contains("not an MCAP file"));
    // A valid MCAP file from someone else.
    let foreign = d.join("foreign.mcap");
    {
        let mut w = mcap::Writer::new(std::io::BufWriter::new(
            std::fs::File::create(&foreign).unwrap(),
        ))
        .unwrap();
        let ch = w
            .add_channel(0, "/camera", "json", &BTreeMap::new())
            .unwrap();
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: 0,
                log_time: 1,
                publish_time: 1,
            },
            b"{}",
        )
        .unwrap();
        w.finish().unwrap();
    }
    let e = expect_err(&foreign, false);
    assert!(
        e.contains("not a gmlg recording") && e.contains("/camera"),
        "{e}"
    );
    // Every cut and a spread of flipped bytes: an Ok or an Err, never a panic.
    let mut rng = 0x9e3779b97f4a7c15u64;
    for k in 0..2000 {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        let mut b = good.clone();
        if k % 2 == 0 {
            b.truncate((rng as usize) % good.len());
        } else {
            let i = (rng as usize) % b.len();
            b[i] ^= 1 << (k % 8);
        }
        let p = d.join("fuzz.mcap");
        std::fs::write(&p, &b).unwrap();
        let _ = read(&p, k % 4 == 1);
    }
    // A state whose bytes were altered (with a valid container) is caught by its hash.
    let bytes = std::fs::read(&m.path).unwrap();
    let rec = read(&m.path, false).unwrap();
    let (s, _) = &rec.states[0];
    let mut bad = s.clone();
    bad.hash = "0000000000000000".into();
    let edited = d.join("edited.mcap");
    write_recording(
        &edited,
        &serde_json::to_value(&rec.meta).unwrap(),
        &[serde_json::to_vec(&bad).unwrap()],
        true,
    );
    let e = expect_err(&edited, false);
    assert!(e.contains("the file is corrupted"), "{e}");
    assert!(!bytes.is_empty());
}

#[test]
fn committed_sample_recording_stays_readable() {
    let p = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/pile_v1.mcap"
    ));
    let rec = read(p, false).unwrap();
    assert_eq!(rec.meta.schema_version, 1);
    assert_eq!(rec.meta.experiment, "pile");
    assert!(!rec.states.is_empty() && !rec.metrics.is_empty());
    assert!(rec.summary().contains("experiment pile"));
    // It was drawn with the first random-number scheme (its metadata names none), so it can be
    // read and rendered but not re-simulated: the refusal names both schemes.
    assert_eq!(rec.meta.random_scheme, 1);
    let r = Rules::builtin(rec.meta.params).unwrap();
    let e = check_replayable(&rec, &r).unwrap_err();
    assert!(
        matches!(
            e,
            RecordingProblem::OtherScheme {
                recorded: 1,
                this: 2
            }
        ),
        "{e}"
    );
    assert!(e.to_string().contains("random-number scheme 1"), "{e}");
}

#[test]
fn committed_scheme_2_recording_replays_exactly_while_the_engine_and_rules_are_unchanged() {
    // `gmlg pile --size 8 --grains 6 --warmup 60 --pg 0.1 --record tests/data/pile_scheme2.mcap
    // --record-every 4 --record-scale 2`, made under random-number scheme 2. A change of the
    // engine that alters a replay of these rules fails here; a new rule set or version is
    // refused by name instead (remake the file then).
    let p = Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/data/pile_scheme2.mcap"
    ));
    let rec = read(p, false).unwrap();
    assert_eq!(rec.meta.random_scheme, 2);
    let r = Rules::builtin(rec.meta.params).unwrap();
    match check_replayable(&rec, &r) {
        Ok(()) => {
            let sum = replay(
                p,
                &rec,
                &r,
                &ReplayOptions {
                    grain: None,
                    verify: true,
                },
                &mut [],
                &|_, _| {},
            )
            .unwrap();
            assert_eq!(sum.hashes_matched as usize, rec.metrics.len());
            // Every state frame but the key frame each stretch starts from.
            assert_eq!(
                (sum.states_matched + sum.stretches) as usize,
                rec.states.len()
            );
        }
        Err(e) => assert!(
            matches!(
                e,
                RecordingProblem::OtherRules { .. } | RecordingProblem::OtherEngine { .. }
            ),
            "{e}"
        ),
    }
}

#[test]
fn png_of_a_tiny_lattice_has_the_right_size_and_colours() {
    let mut w = World::new(4, 4, false).unwrap();
    for j in 0..4 {
        w.set_solid(0, j);
        w.set_sink(3, j);
    }
    use gmlg::ruleset::lattice::NodeState;
    w.set_state(1, 1, NodeState::new(0x40, 0)); // one rest particle
    w.set_state(2, 2, NodeState::new(0x40 | 0x07, 0x38)); // seven particles, three moving
    w.set_state(1, 3, NodeState::new(1, 0)); // one N mover
    let s = 10;
    let opts = RenderOptions {
        scale: s,
        arrows: true,
    };
    let img = render_state(w.width, w.height, &w.node, &w.hb, &opts);
    let (ew, eh) = gmlg::record::render::image_size(4, 4, s);
    assert_eq!((img.width, img.height), (ew, eh));
    let at = |i: usize, j: usize, dx: f64, dy: f64| {
        let (x, y) = gmlg::record::render::node_centre(i, j, s, img.height);
        img.pixel((x + dx) as u32, (y + dy) as u32)
    };
    // Discs shaded by count (off-centre, away from any arrow).
    assert_eq!(at(1, 1, -2.0, 2.0), node_colour(1, 0));
    assert_eq!(at(2, 2, -3.0, 3.0), node_colour(7, 0));
    assert_ne!(node_colour(1, 0), node_colour(7, 0));
    // Walls grey; the rim line between column 2 and the sink column 3.
    assert_eq!(at(0, 2, 0.0, 0.0), SOLID_COLOUR);
    let (x3, y3) = gmlg::record::render::node_centre(3, 1, s, img.height);
    let rim_x = x3 - 3f64.sqrt() / 2.0 * s as f64 / 2.0;
    assert_eq!(img.pixel(rim_x as u32, y3 as u32), RIM_COLOUR);
    // The N mover's arrow points up from its node's centre.
    assert_eq!(at(1, 3, 0.0, -3.0), gmlg::record::render::ARROW_COLOUR);
    assert_ne!(at(1, 3, 0.0, 3.0), gmlg::record::render::ARROW_COLOUR);
    // Empty fluid nodes are background.
    assert_eq!(at(2, 0, 0.0, 0.0), gmlg::record::render::BACKGROUND);

    // The PNG sink writes it with names that sort in time order.
    let d = tmp("png");
    let mut sink = PngSink::create(&d, 1, opts).unwrap();
    for u in [9u64, 10, 100] {
        let mut snap = Snapshot::of(&w);
        snap.update = u;
        sink.frame(&gmlg::record::Frame {
            snap,
            grain: None,
            key: false,
            classes: None,
        })
        .unwrap();
    }
    let mut names: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        vec![
            "frame_u000000000009.png",
            "frame_u000000000010.png",
            "frame_u000000000100.png"
        ]
    );
    let img = image::open(d.join(&names[0])).unwrap();
    assert_eq!((img.width(), img.height()), (ew, eh));
}

#[cfg(feature = "rerun")]
#[test]
fn rrd_decodes_with_rerun_and_holds_the_entities() {
    use gmlg::record::rrd_out::RrdSink;
    let d = tmp("rrd");
    let r = rules();
    let mut p = Pile::new(PileConfig::new(12, 5)).unwrap();
    for _ in 0..100 {
        p.drop_grain(&r).unwrap();
    }
    let path = d.join("pile.rrd");
    let sink = RrdSink::create(&path, 1, RenderOptions::default()).unwrap();
    let mut rec = Recorder::new(
        vec![Box::new(sink)],
        Selection::default(),
        &r,
        5,
        p.stepper.active_region,
    );
    let mut updates = 0;
    for g in 0..5 {
        updates += p.drop_grain_observed(&r, g, &mut rec).unwrap().lifetime;
    }
    rec.finish().unwrap();
    let f = std::io::BufReader::new(std::fs::File::open(&path).unwrap());
    let mut rows: BTreeMap<String, u64> = BTreeMap::new();
    let mut timelines = std::collections::BTreeSet::new();
    for msg in rerun::external::re_log_encoding::DecoderApp::decode_eager(f).unwrap() {
        if let rerun::log::LogMsg::ArrowMsg(_, am) = msg.unwrap() {
            let c = rerun::log::Chunk::from_arrow_msg(&am).unwrap();
            *rows.entry(c.entity_path().to_string()).or_default() += c.num_rows() as u64;
            for t in c.timelines().keys() {
                timelines.insert(t.to_string());
            }
        }
    }
    assert_eq!(rows["/lattice/nodes"], updates);
    assert_eq!(rows["/lattice/image"], updates);
    assert_eq!(rows["/metrics/mass"], updates);
    assert_eq!(rows["/events"], 10);
    assert!(
        rows.contains_key("/lattice"),
        "annotation context: {rows:?}"
    );
    assert!(timelines.contains("update") && timelines.contains("grain"));
}

mod common;
use common::gmlg;
use common::scratch as tmp;

#[test]
fn cli_records_a_pile_and_replays_converts_and_renders_it() {
    let d = tmp("cli");
    let s = |p: &Path| p.display().to_string();
    let mcap = d.join("long.mcap");
    let frames = d.join("frames");
    let base = [
        "pile", "--size", "16", "--grains", "60", "--warmup", "200", "--pmu", "0.34", "--quiet",
    ];
    // A plain run first: its lifetimes fix a threshold that keeps about a quarter of the grains.
    let (c, _, err) = gmlg(&[&base[..], &["--out", &s(&d.join("plain"))]].concat());
    assert_eq!(c, 0, "{err}");
    let plain = std::fs::read_to_string(d.join("plain/grains.csv")).unwrap();
    let rows: Vec<(u64, u64)> = plain
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[0].parse().unwrap(), f[2].parse().unwrap())
        })
        .collect();
    let mut t: Vec<u64> = rows.iter().map(|r| r.1).collect();
    t.sort_unstable();
    let thr = t[t.len() * 3 / 4].to_string();
    let long: Vec<u64> = rows
        .iter()
        .filter(|r| r.1 >= t[t.len() * 3 / 4])
        .map(|r| r.0)
        .collect();
    let (c, _, err) = gmlg(
        &[
            &base[..],
            &[
                "--record-min-lifetime",
                &thr,
                "--record-every",
                "5",
                "--record",
                &s(&mcap),
                "--png",
                &s(&frames),
                "--out",
                &s(&d.join("run")),
            ],
        ]
        .concat(),
    );
    assert_eq!(c, 0, "{err}");
    // Recording does not change the run: the same grains.csv as without it.
    assert_eq!(
        std::fs::read_to_string(d.join("run/grains.csv")).unwrap(),
        plain
    );
    assert!(!long.is_empty() && long.len() < 60);
    let (c, out, err) = gmlg(&["replay", &s(&mcap), "--info"]);
    assert_eq!(c, 0, "{err}");
    assert!(
        out.contains(&format!("grains recorded: {}", long.len())),
        "{out}"
    );
    let (c, out, err) = gmlg(&["replay", &s(&mcap), "--quiet"]);
    assert_eq!(c, 0, "{err}");
    assert!(out.contains("exact replay:"), "{out}");
    let g = long[0].to_string();
    let one = d.join("one");
    let (c, out, err) = gmlg(&[
        "replay",
        &s(&mcap),
        "--grain",
        &g,
        "--png",
        &s(&one),
        "--quiet",
    ]);
    assert_eq!(c, 0, "{err}");
    assert!(out.contains("1 stretch(es)"), "{out}");
    let t_one = rows.iter().find(|r| r.0 == long[0]).unwrap().1 as usize;
    assert_eq!(std::fs::read_dir(&one).unwrap().count(), t_one + 1);
    assert!(std::fs::read_dir(&frames).unwrap().count() > 0);
    if cfg!(feature = "rerun") {
        let rrd = d.join("long.rrd");
        let (c, out, err) = gmlg(&["replay", &s(&mcap), "--to", &s(&rrd), "--quiet"]);
        assert_eq!(c, 0, "{err}");
        assert!(out.contains("open with `rerun"), "{out}");
        assert!(std::fs::metadata(&rrd).unwrap().len() > 1000);
    }
    // Bad input (an unreadable file, a bad usage): one-line errors, exit code 2.
    let (c, _, err) = gmlg(&["replay", &s(&d.join("run/grains.csv"))]);
    assert_eq!(c, 2);
    assert!(err.contains("not an MCAP file"), "{err}");
    let (c, _, err) = gmlg(&["gas", "--steps", "3", "--record", &s(&d.join("x.txt"))]);
    assert_eq!(c, 2);
    assert!(err.contains(".mcap"), "{err}");
    let (c, _, err) = gmlg(&[
        "gas",
        "--steps",
        "3",
        "--record-grains",
        "1..3",
        "--record",
        &s(&d.join("g.mcap")),
    ]);
    assert_eq!(c, 2);
    assert!(err.contains("a gas has no grains"), "{err}");
    let (c, _, err) = gmlg(&[
        "pile",
        "--record-grains",
        "5..2",
        "--record",
        &s(&d.join("p.mcap")),
        "--out",
        &s(&d.join("p")),
    ]);
    assert_eq!(c, 2);
    assert!(err.contains("the range is empty"), "{err}");
}

#[test]
fn cli_gas_and_silo_record_and_replay_exactly() {
    let d = tmp("cli2");
    let s = |p: &Path| p.display().to_string();
    let gas = d.join("gas.mcap");
    let (c, _, err) = gmlg(&[
        "gas",
        "--width",
        "32",
        "--height",
        "24",
        "--steps",
        "40",
        "--pg",
        "0.1",
        "--record",
        &s(&gas),
        "--record-every",
        "10",
    ]);
    assert_eq!(c, 0, "{err}");
    let (c, out, err) = gmlg(&["replay", &s(&gas), "--quiet"]);
    assert_eq!(c, 0, "{err}");
    assert!(
        out.contains("40 updates re-simulated, 40 recorded state hashes"),
        "{out}"
    );
    let silo = d.join("silo.mcap");
    let (c, _, err) = gmlg(&[
        "silo",
        "--width",
        "12",
        "--grains",
        "40",
        "--record-grains",
        "10..30",
        "--record-every",
        "7",
        "--record",
        &s(&silo),
        "--out",
        &s(&d.join("silo")),
        "--quiet",
    ]);
    assert_eq!(c, 0, "{err}");
    let (c, out, err) = gmlg(&["replay", &s(&silo), "--quiet"]);
    assert_eq!(c, 0, "{err}");
    // 20 grains × 10 updates each, re-simulated with the recorded pourings.
    assert!(
        out.contains("200 updates re-simulated, 200 recorded state hashes"),
        "{out}"
    );
}

#[cfg(unix)]
#[test]
fn ctrl_c_leaves_a_readable_recording() {
    let d = tmp("ctrlc");
    let mcap = d.join("run.mcap");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_gmlg"))
        .args([
            "pile",
            "--size",
            "24",
            "--grains",
            "1000000",
            "--warmup",
            "0",
            "--record",
            mcap.to_str().unwrap(),
            "--out",
            d.join("run").to_str().unwrap(),
            "--quiet",
        ])
        .spawn()
        .unwrap();
    // Wait until it has recorded something, then interrupt it as Ctrl-C would.
    let t0 = std::time::Instant::now();
    while std::fs::metadata(&mcap).map_or(0, |m| m.len()) < 300_000 {
        assert!(t0.elapsed().as_secs() < 120, "nothing recorded");
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    // SAFETY: sending SIGINT to our own child process.
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let st = child.wait().unwrap();
    assert_eq!(st.code(), Some(130), "interrupted runs exit with 130");
    let rec = read(&mcap, false).expect("a complete MCAP file after Ctrl-C");
    assert!(rec.truncated.is_none());
    assert!(!rec.states.is_empty());
    let (c, out, err) = gmlg(&["replay", mcap.to_str().unwrap(), "--quiet"]);
    assert_eq!(c, 0, "{err}");
    assert!(out.contains("exact replay:"), "{out}");
}

#[test]
fn metrics_agree_with_the_world_totals() {
    let r = rules();
    let mut w = World::closed_box(37, 29).unwrap();
    w.fill_random(0.3, 0.2, 11).unwrap();
    let mut stepper = gmlg::Stepper::new();
    for _ in 0..5 {
        let st = stepper.step(&mut w, &r, 11);
        let m = gmlg::record::Metrics::of(&w, &st, None);
        let t = w.totals();
        assert_eq!(
            (m.mass, m.kinetic, m.potential, m.fluidized),
            (t.mass, t.kinetic, t.potential, t.fluidized)
        );
        assert_eq!(m.hash, format!("{:016x}", w.state_hash()));
        assert!(m.mass > 0 && m.potential > 0 && m.kinetic > 0);
    }
}

/// A recording holding `meta` and the given state messages (a valid MCAP container).
fn write_recording(path: &Path, meta: &serde_json::Value, states: &[Vec<u8>], finish: bool) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(path).unwrap(),
    ))
    .unwrap();
    let mut md = BTreeMap::new();
    md.insert("json".into(), meta.to_string());
    w.write_metadata(&mcap::records::Metadata {
        name: "gmlg".into(),
        metadata: md,
    })
    .unwrap();
    let ch = w
        .add_channel(0, TOPIC_STATE, "json", &BTreeMap::new())
        .unwrap();
    for (k, s) in states.iter().enumerate() {
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: k as u32,
                log_time: k as u64,
                publish_time: k as u64,
            },
            s,
        )
        .unwrap();
    }
    if finish {
        w.finish().unwrap();
    } else {
        w.flush().unwrap();
        std::mem::forget(w);
    }
}

#[test]
fn metadata_that_no_run_could_have_written_is_refused_naming_the_field() {
    let d = tmp("bad-meta");
    let m = record_pile(&d, "good.mcap", Selection::default(), 6);
    let rec = read(&m.path, false).unwrap();
    let states: Vec<Vec<u8>> = rec
        .states
        .iter()
        .map(|(s, _)| serde_json::to_vec(s).unwrap())
        .collect();
    let meta = serde_json::to_value(&rec.meta).unwrap();
    // The unedited metadata reads back.
    let same = d.join("same.mcap");
    write_recording(&same, &meta, &states, true);
    assert_eq!(read(&same, false).unwrap().states.len(), states.len());
    let edits: &[(&str, serde_json::Value, &str)] = &[
        (
            "experiment",
            "gas!".into(),
            r#"experiment "gas!" is not one of gas, pile, silo"#,
        ),
        (
            "params",
            serde_json::json!({"p_k": 0.5, "p_mu": 1.5, "p_g": 0.15}),
            "p_mu",
        ),
        (
            "params",
            serde_json::json!({"p_k": -0.1, "p_mu": 0.5, "p_g": 0.15}),
            "p_k",
        ),
        ("width", 1.into(), "at least 2"),
        ("height", (1u64 << 31).into(), "the limit is"),
        ("rules_hash", "xyz".into(), "16 hex digits"),
        (
            "selection",
            serde_json::json!({"grains": null, "min_lifetime": null, "every": 0}),
            "every 0 updates",
        ),
        (
            "selection",
            serde_json::json!({"grains": [5, 5], "min_lifetime": null, "every": 1}),
            "grain range 5..5 is empty",
        ),
    ];
    for (field, value, says) in edits {
        let mut m = meta.clone();
        m[*field] = value.clone();
        let p = d.join("edited.mcap");
        write_recording(&p, &m, &states, true);
        let e = expect_err(&p, false);
        assert!(
            e.contains("gmlg metadata record") && e.contains(says),
            "{field}: {e}"
        );
        let (c, out, err) = common::gmlg(&["replay", p.to_str().unwrap(), "--info"]);
        assert_eq!(c, 2, "{field}: {err}");
        assert!(out.is_empty() && err.contains(says), "{field}: {err}");
    }
    // Cut before its first state frame: nothing to replay, even with --allow-truncated.
    let p = d.join("no-frame.mcap");
    write_recording(&p, &meta, &[], false);
    let e = expect_err(&p, true);
    assert!(e.contains("nothing to replay"), "{e}");
    let frames = d.join("no-frame-pngs");
    let (c, _, err) = common::gmlg(&[
        "replay",
        p.to_str().unwrap(),
        "--allow-truncated",
        "--png",
        frames.to_str().unwrap(),
    ]);
    assert_eq!(c, 2, "{err}");
    assert!(err.contains("nothing to replay"), "{err}");
    assert!(!frames.exists(), "nothing written");
}
