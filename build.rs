//! Expands `rules/*.rules` into static transition tables (`OUT_DIR/tables.rs`) and each
//! family's rule circuit (its words and its straight-line bit-sliced code).
//!
//! The parser, expander, validator and circuit synthesis are `src/ruleset/`, the same module
//! the library uses at run time. A rule file that is malformed, breaks an invariant, conflicts
//! or leaves an input uncovered stops the build with `path:line:column: message`; a circuit
//! that does not reproduce its table on every care point stops it too.

#[allow(dead_code, unused_imports)]
#[path = "src/ruleset/mod.rs"]
mod ruleset;

use proc_macro2::{Literal, TokenStream};
use quote::quote;
use std::path::Path;

fn family_tokens(prefix: &str, f: &ruleset::FamilyTable) -> TokenStream {
    let entries = quote::format_ident!("{}_ENTRIES", prefix);
    let prog = quote::format_ident!("{}_PROG", prefix);
    let ctx = quote::format_ident!("{}_CTX", prefix);
    let e = f.entries.iter().map(|v| Literal::u32_unsuffixed(*v));
    let p = f.prog.iter().map(|v| Literal::u32_unsuffixed(*v));
    let c = f.ctx_bits.iter().map(|v| Literal::u8_unsuffixed(*v));
    let ne = f.entries.len();
    let np = f.prog.len();
    quote! {
        pub(crate) static #entries: [u32; #ne] = [#(#e),*];
        pub(crate) static #prog: [u32; #np] = [#(#p),*];
        pub(crate) static #ctx: &[u8] = &[#(#c),*];
    }
}

/// Straight-line bit-sliced code of a circuit: `fn NAME(v: &[u64; variables]) -> [u64;
/// outputs]`, one statement per node, multiplexers with a constant input written as the gate
/// they are.
fn circuit_fn(name: &str, c: &ruleset::circuit::Circuit) -> TokenStream {
    use ruleset::circuit::{FALSE, TRUE};
    let f = quote::format_ident!("{}", name);
    // Values in one array indexed by node id, not one `let` per node: thousands of nested
    // `let` scopes overflow the compiler's stack when it writes their debug information.
    let val = |k: u32| match k {
        FALSE => quote! { 0u64 },
        TRUE => quote! { !0u64 },
        _ => {
            let i = Literal::usize_unsuffixed(k as usize);
            quote! { n[#i] }
        }
    };
    let stmts = c.nodes.iter().enumerate().map(|(k, &(v, lo, hi))| {
        let n = Literal::usize_unsuffixed(k + 2);
        let x = Literal::usize_unsuffixed(v as usize);
        let e = match (lo, hi) {
            (FALSE, TRUE) => quote! { v[#x] },
            (TRUE, FALSE) => quote! { !v[#x] },
            (FALSE, h) => {
                let h = val(h);
                quote! { v[#x] & #h }
            }
            (l, FALSE) => {
                let l = val(l);
                quote! { !v[#x] & #l }
            }
            (TRUE, h) => {
                let h = val(h);
                quote! { !v[#x] | #h }
            }
            (l, TRUE) => {
                let l = val(l);
                quote! { v[#x] | #l }
            }
            (l, h) => {
                let (l, h) = (val(l), val(h));
                quote! { (v[#x] & #h) | (!v[#x] & #l) }
            }
        };
        quote! { n[#n] = #e; }
    });
    let outs = c.outputs.iter().map(|&(_, r)| val(r));
    let nv = c.n_vars();
    let no = c.outputs.len();
    let nn = c.nodes.len() + 2;
    quote! {
        #[inline(never)]
        pub(crate) fn #f(v: &[u64; #nv]) -> [u64; #no] {
            let mut n = [0u64; #nn];
            #(#stmts)*
            [#(#outs),*]
        }
    }
}

fn main() {
    let dir = Path::new("rules");
    println!("cargo:rerun-if-changed=rules");
    println!("cargo:rerun-if-changed=src/ruleset");
    let mut sources = Vec::new();
    for name in ruleset::RULE_FILES {
        let p = dir.join(name);
        println!("cargo:rerun-if-changed={}", p.display());
        match std::fs::read(&p) {
            Ok(b) => sources.push((p.display().to_string(), b)),
            Err(e) => {
                eprintln!("{}:1:1: cannot read: {e}", p.display());
                std::process::exit(1);
            }
        }
    }
    let compiled = match ruleset::compile(&sources) {
        Ok(c) => c,
        Err(errors) => {
            for e in &errors {
                eprintln!("{}", e.with_caret());
            }
            std::process::exit(1);
        }
    };
    let t = &compiled.tables;
    let exprs = t.exprs.iter().map(|p| {
        let terms = p.terms.iter().map(|(m, c)| {
            let (a, b, g) = (m[0], m[1], m[2]);
            let (n, d) = (
                Literal::i128_unsuffixed(c.num),
                Literal::i128_unsuffixed(c.den),
            );
            quote! { (#a, #b, #g, #n, #d) }
        });
        quote! { &[#(#terms),*] }
    });
    let hashes = t.hashes.iter().map(|(n, h)| quote! { (#n, #h) });
    let fams = [
        family_tokens("COLLISION", &t.collision),
        family_tokens("FRICTION", &t.friction),
        family_tokens("GRAVITY", &t.gravity),
        family_tokens("BOND", &t.bond),
        family_tokens("SUPPORT", &t.support),
    ];
    // Every family's circuit, checked on every care point of its table before it is emitted.
    let mut circuit_words = Vec::new();
    let mut circuit_lines = String::new();
    let mut circuit_fns = Vec::new();
    for ((name, f), file) in t.families().into_iter().zip(ruleset::RULE_FILES) {
        let c = ruleset::circuit::Circuit::synthesize(f);
        if let Err(m) = c.check(f) {
            eprintln!("rules/{file}: the {name} circuit does not reproduce the table: {m}");
            std::process::exit(1);
        }
        // Shown by `cargo build -vv`; also in the generated file's header and `gmlg rules
        // circuits`.
        println!(
            "circuit {name}: {} nodes, {} word operations, depth {}",
            c.nodes.len(),
            c.operations(),
            c.depth()
        );
        circuit_lines.push_str(&format!(
            "// circuit {name}: {} nodes, {} variables, {} outputs, depth {}, checked on {} points\n",
            c.nodes.len(),
            c.n_vars(),
            c.outputs.len(),
            c.depth(),
            ruleset::circuit::Circuit::care_points(f),
        ));
        let w = c.to_words().into_iter().map(Literal::u32_unsuffixed);
        circuit_words.push(quote! { &[#(#w),*] });
        circuit_fns.push(circuit_fn(&format!("{name}_circuit"), &c));
    }
    let version = ruleset::GENERATOR_VERSION;
    let persist = t.persist;
    let memory = t.memory;
    let body = quote! {
        /// Version of the generator that wrote these tables.
        pub(crate) const GENERATOR: &str = #version;
        /// FNV-1a 64 hash of each rule file these tables were expanded from.
        pub(crate) static RULE_HASHES: &[(&str, u64)] = &[#(#hashes),*];
        /// Probability expressions: terms (e_pk, e_pmu, e_pg, numerator, denominator).
        pub(crate) static EXPRS: &[&[(u8, u8, u8, i128, i128)]] = &[#(#exprs),*];
        pub(crate) const PERSIST: u32 = #persist;
        /// Support memory mode (0 off).
        pub(crate) const MEMORY: u8 = #memory;
        #(#fams)*
        /// Each family's rule circuit (`ruleset::circuit::Circuit::to_words`), in family order.
        pub(crate) static CIRCUITS: [&[u32]; 5] = [#(#circuit_words),*];
        #(#circuit_fns)*
    };
    let mut header = format!(
        "// @generated by build.rs ({version}) from rules/ — do not edit.\n// rules hash {:016x}\n",
        t.rules_hash()
    );
    for (n, h) in &t.hashes {
        header.push_str(&format!("// {n}: fnv1a64 {h:016x}\n"));
    }
    header.push_str(&circuit_lines);
    let out = Path::new(&std::env::var("OUT_DIR").expect("OUT_DIR")).join("tables.rs");
    std::fs::write(&out, format!("{header}{body}\n")).expect("write tables.rs");
}
