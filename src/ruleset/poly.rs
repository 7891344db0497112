//! Probability expressions: exact polynomials in p_k, p_mu, p_g with rational coefficients.
//! Sums to one are checked as polynomial identities; non-negativity on [0,1]³ is proven with
//! Bernstein coefficients (with a grid search for a counterexample when that is inconclusive).

use std::collections::BTreeMap;
use std::fmt;

/// Parameter names, in exponent order.
pub const PARAM_NAMES: [&str; 3] = ["p_k", "p_mu", "p_g"];

fn gcd(a: i128, b: i128) -> i128 {
    let (mut a, mut b) = (a.abs(), b.abs());
    while b != 0 {
        let t = a % b;
        a = b;
        b = t;
    }
    a
}

/// An exact rational number.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Rat {
    pub num: i128,
    pub den: i128,
}

#[allow(clippy::should_implement_trait)]
impl Rat {
    pub const ZERO: Rat = Rat { num: 0, den: 1 };
    pub const ONE: Rat = Rat { num: 1, den: 1 };
    pub fn new(num: i128, den: i128) -> Option<Rat> {
        if den == 0 {
            return None;
        }
        let g = gcd(num, den).max(1);
        let s = if den < 0 { -1 } else { 1 };
        Some(Rat {
            num: s * num / g,
            den: s * den / g,
        })
    }
    pub fn int(n: i128) -> Rat {
        Rat { num: n, den: 1 }
    }
    pub fn add(self, o: Rat) -> Option<Rat> {
        let n = self
            .num
            .checked_mul(o.den)?
            .checked_add(o.num.checked_mul(self.den)?)?;
        Rat::new(n, self.den.checked_mul(o.den)?)
    }
    pub fn mul(self, o: Rat) -> Option<Rat> {
        Rat::new(self.num.checked_mul(o.num)?, self.den.checked_mul(o.den)?)
    }
    pub fn neg(self) -> Rat {
        Rat {
            num: -self.num,
            den: self.den,
        }
    }
    pub fn is_zero(self) -> bool {
        self.num == 0
    }
    pub fn to_f64(self) -> f64 {
        self.num as f64 / self.den as f64
    }
}

impl fmt::Display for Rat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.den == 1 {
            write!(f, "{}", self.num)
        } else {
            write!(f, "{}/{}", self.num, self.den)
        }
    }
}

/// Exponents of (p_k, p_mu, p_g).
pub type Mono = [u8; 3];

/// A polynomial with rational coefficients; zero coefficients are never stored.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Poly {
    pub terms: BTreeMap<Mono, Rat>,
}

/// Arithmetic overflowed the exact representation (absurdly large expression).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Overflow;

#[allow(clippy::should_implement_trait)]
impl Poly {
    pub fn zero() -> Poly {
        Poly::default()
    }
    pub fn constant(c: Rat) -> Poly {
        let mut p = Poly::zero();
        if !c.is_zero() {
            p.terms.insert([0, 0, 0], c);
        }
        p
    }
    pub fn one() -> Poly {
        Poly::constant(Rat::ONE)
    }
    pub fn var(i: usize) -> Poly {
        let mut m = [0u8; 3];
        m[i] = 1;
        let mut p = Poly::zero();
        p.terms.insert(m, Rat::ONE);
        p
    }
    pub fn is_zero(&self) -> bool {
        self.terms.is_empty()
    }
    pub fn add(&self, o: &Poly) -> Result<Poly, Overflow> {
        let mut r = self.clone();
        for (m, c) in &o.terms {
            let e = r
                .terms
                .get(m)
                .copied()
                .unwrap_or(Rat::ZERO)
                .add(*c)
                .ok_or(Overflow)?;
            if e.is_zero() {
                r.terms.remove(m);
            } else {
                r.terms.insert(*m, e);
            }
        }
        Ok(r)
    }
    pub fn neg(&self) -> Poly {
        Poly {
            terms: self.terms.iter().map(|(m, c)| (*m, c.neg())).collect(),
        }
    }
    pub fn sub(&self, o: &Poly) -> Result<Poly, Overflow> {
        self.add(&o.neg())
    }
    pub fn mul(&self, o: &Poly) -> Result<Poly, Overflow> {
        let mut r = Poly::zero();
        for (m1, c1) in &self.terms {
            for (m2, c2) in &o.terms {
                let mut m = [0u8; 3];
                for i in 0..3 {
                    m[i] = m1[i]
                        .checked_add(m2[i])
                        .filter(|e| *e <= 64)
                        .ok_or(Overflow)?;
                }
                let c = c1.mul(*c2).ok_or(Overflow)?;
                let mut t = Poly::zero();
                t.terms.insert(m, c);
                r = r.add(&t)?;
            }
        }
        Ok(r)
    }
    pub fn scale(&self, c: Rat) -> Result<Poly, Overflow> {
        self.mul(&Poly::constant(c))
    }
    pub fn degree(&self, i: usize) -> u8 {
        self.terms.keys().map(|m| m[i]).max().unwrap_or(0)
    }
    pub fn eval(&self, p: [f64; 3]) -> f64 {
        self.terms
            .iter()
            .map(|(m, c)| {
                c.to_f64()
                    * p[0].powi(m[0] as i32)
                    * p[1].powi(m[1] as i32)
                    * p[2].powi(m[2] as i32)
            })
            .sum()
    }
    /// The polynomial with p_k set to zero.
    pub fn at_pk_zero(&self) -> Poly {
        Poly {
            terms: self
                .terms
                .iter()
                .filter(|(m, _)| m[0] == 0)
                .map(|(m, c)| (*m, *c))
                .collect(),
        }
    }
    /// `Ok(())` when p ≥ 0 on [0,1]³; `Err(point)` with a point where it is negative.
    pub fn check_nonneg(&self) -> Result<(), [f64; 3]> {
        if self.bernstein_nonneg(0) || self.bernstein_nonneg(2) || self.bernstein_nonneg(6) {
            return Ok(());
        }
        let n = 24;
        for a in 0..=n {
            for b in 0..=n {
                for c in 0..=n {
                    let x = [
                        a as f64 / n as f64,
                        b as f64 / n as f64,
                        c as f64 / n as f64,
                    ];
                    if self.eval(x) < -1e-12 {
                        return Err(x);
                    }
                }
            }
        }
        Ok(())
    }
    fn bernstein_nonneg(&self, elevate: u8) -> bool {
        let deg: Vec<usize> = (0..3)
            .map(|i| (self.degree(i) + elevate) as usize)
            .collect();
        if deg.iter().map(|d| d + 1).product::<usize>() > 100_000 {
            return false;
        }
        let binom = |n: usize, k: usize| -> f64 {
            let mut r = 1.0;
            for i in 0..k {
                r = r * (n - i) as f64 / (i + 1) as f64;
            }
            r
        };
        for j0 in 0..=deg[0] {
            for j1 in 0..=deg[1] {
                for j2 in 0..=deg[2] {
                    let j = [j0, j1, j2];
                    let mut b = 0.0;
                    for (m, c) in &self.terms {
                        if (0..3).all(|i| m[i] as usize <= j[i]) {
                            let mut f = c.to_f64();
                            for i in 0..3 {
                                f *= binom(j[i], m[i] as usize) / binom(deg[i], m[i] as usize);
                            }
                            b += f;
                        }
                    }
                    if b < -1e-12 {
                        return false;
                    }
                }
            }
        }
        true
    }
}

impl fmt::Display for Poly {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.terms.is_empty() {
            return write!(f, "0");
        }
        let mut first = true;
        for (m, c) in self.terms.iter().rev() {
            let mut c = *c;
            if first {
                if c.num < 0 {
                    write!(f, "-")?;
                    c = c.neg();
                }
            } else if c.num < 0 {
                write!(f, " - ")?;
                c = c.neg();
            } else {
                write!(f, " + ")?;
            }
            first = false;
            let mut factors: Vec<String> = Vec::new();
            if c != Rat::ONE || m.iter().all(|e| *e == 0) {
                factors.push(c.to_string());
            }
            for i in 0..3 {
                match m[i] {
                    0 => {}
                    1 => factors.push(PARAM_NAMES[i].to_string()),
                    e => factors.push(format!("{}^{}", PARAM_NAMES[i], e)),
                }
            }
            write!(f, "{}", factors.join("*"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn one_minus_p_is_nonneg_and_sums() {
        let p = Poly::var(0);
        let q = Poly::one().sub(&p).unwrap();
        assert_eq!(p.add(&q).unwrap(), Poly::one());
        assert!(q.check_nonneg().is_ok());
        assert!(
            p.sub(&Poly::constant(Rat::new(1, 2).unwrap()))
                .unwrap()
                .check_nonneg()
                .is_err()
        );
        let prod = q.mul(&q).unwrap().mul(&Poly::var(1)).unwrap();
        assert!(prod.check_nonneg().is_ok());
    }
}
