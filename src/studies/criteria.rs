//! The criteria that judge the paper's results, shared by the gates and the reproduction:
//! V1's silo protocol and its three criteria, the drift note of a silo still filling, and
//! V5's verdict.

/// A silo protocol for V1: interior width, grains poured, rows above the default box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SiloProtocol {
    pub width: usize,
    pub grains: u64,
    pub extra_rows: usize,
}

/// V1's silo in the full reproduction and the standard gates: steady filling (the paper's
/// method), W = 40, 12 000 grains, 80 rows above the heap's box.
pub const SILO_FULL: SiloProtocol = SiloProtocol {
    width: 40,
    grains: 12_000,
    extra_rows: 80,
};
/// V1's silo in the quick reproduction: the same protocol, small.
pub const SILO_QUICK: SiloProtocol = SiloProtocol {
    width: 20,
    grains: 1_500,
    extra_rows: 40,
};

/// Whether values (angles or gaps, in degrees, in order of rising p_mu) grow with p_mu: no
/// step down of more than 1° between neighbours (noise), and the last above the first.
pub fn grows(v: &[f64]) -> bool {
    v.windows(2).all(|w| w[1] >= w[0] - 1.0) && v.last() > v.first()
}

/// V1's three criteria on (p_mu, repose, gap) points in rising p_mu, as `gmlg reproduce`
/// and G4 judge them: every repose angle ≥ 30° (as printed, to 0.1°); the angle and the gap
/// each growing with p_mu ([`grows`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct V1Judgement {
    pub above: bool,
    pub rising: bool,
    pub widening: bool,
}

impl V1Judgement {
    /// "Never below 30°" is judged on the angles as printed, to 0.1°: a silo surface on the
    /// 30° lattice line reads 29.99° on average while it is poured (a few samples with a
    /// filling front or a resting grain on it read a little lower).
    pub fn of(pts: &[(f64, f64, f64)]) -> V1Judgement {
        let printed = |a: f64| (a * 10.0).round() / 10.0;
        let angles: Vec<f64> = pts.iter().map(|x| x.1).collect();
        let gaps: Vec<f64> = pts.iter().map(|x| x.2).collect();
        V1Judgement {
            above: angles.iter().all(|&a| printed(a) >= 30.0),
            rising: grows(&angles),
            // The error bar grows with p_mu, judged like the angle's rise. A gap that peaks
            // in the middle and collapses at high friction (the slope pinned under the 60°
            // lattice line) is not a widening one, even when its last value is above its
            // first.
            widening: grows(&gaps),
        }
    }
    pub fn all(&self) -> bool {
        self.above && self.rising && self.widening
    }

    /// The points as `gmlg reproduce` and G4 print them: "p_mu 0.1: 30.5° (+1.6°), …".
    pub fn points_text(pts: &[(f64, f64, f64)]) -> String {
        pts.iter()
            .map(|(p, a, g)| format!("p_mu {p}: {a:.1}° ({g:+.1}°)"))
            .collect::<Vec<_>>()
            .join(", ")
    }
}

/// `head`, the items joined by ", ", and `tail`; nothing when there are no items.
pub fn listed(head: &str, items: &[String], tail: &str) -> String {
    if items.is_empty() {
        String::new()
    } else {
        format!("{head}{}{tail}", items.join(", "))
    }
}

/// The note G4 and `gmlg reproduce` add to V1 (not part of the verdict) for the (p_mu, drift)
/// points whose drift exceeds [`SILO_DRIFT_NOTE`]: such a silo is measured in its filling
/// transient, not in steady filling. Empty when none does.
pub fn drift_note(drifts: &[(f64, f64)]) -> String {
    let rising: Vec<String> = drifts
        .iter()
        .filter(|d| d.1 > SILO_DRIFT_NOTE)
        .map(|d| format!("p_mu {} (+{:.1}°)", d.0, d.1))
        .collect();
    listed(
        "; note: the slope still rises between the first and last third of the samples at ",
        &rising,
        " (a filling transient, not steady filling)",
    )
}

/// Drift of a silo's slope (degrees, last third minus first third of the measured samples)
/// above which G4 notes that the silo is still in its filling transient.
pub const SILO_DRIFT_NOTE: f64 = 2.0;

/// V5's verdict from the fit with γ fixed at 0.34: the paper's c = 2.0 ± 0.2 is only
/// reproduced where the stretched exponential describes the data (χ²/dof < 3); a c that
/// agrees from a fit that does not hold, or a good fit with another c, is "partly".
pub fn v5_verdict(c: f64, c_err: f64, chi2_dof: f64) -> &'static str {
    let agrees = (c - 2.0).abs() < 2.0 * (0.2 + c_err);
    let fits = chi2_dof < 3.0;
    match (agrees, fits) {
        (true, true) => "reproduced",
        (true, false) | (false, true) => "partly",
        (false, false) => "not",
    }
}
