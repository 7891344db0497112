//! Probability expressions: a recursive-descent parser that evaluates `+ - * / ^`, numbers,
//! the parameters p_k, p_mu, p_g and `let` names into exact polynomials as it reads.

use super::{MAX_NESTING, PErr};
use crate::ruleset::poly::{Overflow, PARAM_NAMES, Poly, Rat};
use std::collections::BTreeMap;

/// Recursive-descent parser of probability expressions.
struct ExprParser<'a> {
    chars: Vec<char>,
    pos: usize,
    base_col: usize,
    lets: &'a BTreeMap<String, Poly>,
    depth: usize,
}

impl ExprParser<'_> {
    fn col(&self) -> usize {
        self.base_col + self.pos
    }
    fn skip_ws(&mut self) {
        while self.pos < self.chars.len() && self.chars[self.pos].is_whitespace() {
            self.pos += 1;
        }
    }
    fn peek(&mut self) -> Option<char> {
        self.skip_ws();
        self.chars.get(self.pos).copied()
    }
    fn ovf(&self) -> PErr {
        (
            self.col(),
            "expression too large to evaluate exactly".into(),
        )
    }
    fn parse_all(&mut self) -> Result<Poly, PErr> {
        let p = self.sum()?;
        if let Some(c) = self.peek() {
            return Err((self.col(), format!("unexpected '{c}' in expression")));
        }
        Ok(p)
    }
    fn sum(&mut self) -> Result<Poly, PErr> {
        let mut acc = self.product()?;
        loop {
            match self.peek() {
                Some('+') => {
                    self.pos += 1;
                    let r = self.product()?;
                    acc = acc.add(&r).map_err(|_: Overflow| self.ovf())?;
                }
                Some('-') => {
                    self.pos += 1;
                    let r = self.product()?;
                    acc = acc.sub(&r).map_err(|_| self.ovf())?;
                }
                _ => return Ok(acc),
            }
        }
    }
    fn product(&mut self) -> Result<Poly, PErr> {
        let mut acc = self.power()?;
        loop {
            match self.peek() {
                Some('*') => {
                    self.pos += 1;
                    let r = self.power()?;
                    acc = acc.mul(&r).map_err(|_| self.ovf())?;
                }
                Some('/') => {
                    self.pos += 1;
                    let col = self.col();
                    let r = self.power()?;
                    let c = match r.terms.len() {
                        1 if r.terms.contains_key(&[0, 0, 0]) => r.terms[&[0, 0, 0]],
                        0 => return Err((col, "division by zero".into())),
                        _ => return Err((col, "division is only by a constant".into())),
                    };
                    let inv =
                        Rat::new(c.den, c.num).ok_or((col, "division by zero".to_string()))?;
                    acc = acc.scale(inv).map_err(|_| self.ovf())?;
                }
                _ => return Ok(acc),
            }
        }
    }
    fn power(&mut self) -> Result<Poly, PErr> {
        let base = self.unary()?;
        if self.peek() == Some('^') {
            self.pos += 1;
            self.skip_ws();
            let col = self.col();
            let mut n = 0u32;
            let mut any = false;
            while let Some(c) = self.chars.get(self.pos).filter(|c| c.is_ascii_digit()) {
                n = n
                    .saturating_mul(10)
                    .saturating_add(c.to_digit(10).unwrap_or(0));
                self.pos += 1;
                any = true;
            }
            if !any {
                return Err((col, "expected an integer exponent after '^'".into()));
            }
            if n > 16 {
                return Err((col, format!("exponent {n} too large (at most 16)")));
            }
            let mut r = Poly::one();
            for _ in 0..n {
                r = r.mul(&base).map_err(|_| self.ovf())?;
            }
            return Ok(r);
        }
        Ok(base)
    }
    fn unary(&mut self) -> Result<Poly, PErr> {
        match self.peek() {
            Some('-') => {
                self.pos += 1;
                Ok(self.unary()?.neg())
            }
            Some('(') => {
                let col = self.col();
                self.depth += 1;
                if self.depth > MAX_NESTING {
                    return Err((
                        col,
                        format!("expression nested deeper than {MAX_NESTING} parentheses"),
                    ));
                }
                self.pos += 1;
                let p = self.sum()?;
                if self.peek() != Some(')') {
                    return Err((self.col(), "expected ')'".into()));
                }
                self.pos += 1;
                self.depth -= 1;
                Ok(p)
            }
            Some(c) if c.is_ascii_digit() || c == '.' => self.number(),
            Some(c) if c.is_alphabetic() || c == '_' => {
                let col = self.col();
                let mut s = String::new();
                while let Some(c) = self
                    .chars
                    .get(self.pos)
                    .filter(|c| c.is_alphanumeric() || **c == '_')
                {
                    s.push(*c);
                    self.pos += 1;
                }
                if let Some(i) = PARAM_NAMES.iter().position(|n| *n == s) {
                    return Ok(Poly::var(i));
                }
                if let Some(p) = self.lets.get(&s) {
                    return Ok(p.clone());
                }
                Err((
                    col,
                    format!(
                        "unknown parameter '{s}' (known: p_k, p_mu, p_g and names defined by `let`)"
                    ),
                ))
            }
            Some(c) => Err((self.col(), format!("unexpected '{c}' in expression"))),
            None => Err((self.col(), "expression expected".into())),
        }
    }
    fn number(&mut self) -> Result<Poly, PErr> {
        let col = self.col();
        let mut int: i128 = 0;
        let mut den: i128 = 1;
        let mut digits = 0;
        let mut seen_dot = false;
        while let Some(c) = self.chars.get(self.pos).copied() {
            if c.is_ascii_digit() {
                digits += 1;
                if digits > 18 {
                    return Err((col, "number has too many digits (at most 18)".into()));
                }
                int = int * 10 + c.to_digit(10).unwrap_or(0) as i128;
                if seen_dot {
                    den *= 10;
                }
            } else if c == '.' && !seen_dot {
                seen_dot = true;
            } else {
                break;
            }
            self.pos += 1;
        }
        if digits == 0 {
            return Err((col, "malformed number".into()));
        }
        Ok(Poly::constant(
            Rat::new(int, den).ok_or((col, "malformed number".to_string()))?,
        ))
    }
}

/// Parse an expression; `base_col` is the 1-based column of its first character.
pub(super) fn parse_expr(
    text: &str,
    base_col: usize,
    lets: &BTreeMap<String, Poly>,
) -> Result<Poly, PErr> {
    let mut p = ExprParser {
        chars: text.chars().collect(),
        pos: 0,
        base_col,
        lets,
        depth: 0,
    };
    p.parse_all()
}
