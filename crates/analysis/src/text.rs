//! Text dumps for `--emit dae` and `--emit blt`: compact, stable, no ids.

use crate::{AliasTarget, Block, CAction, CausalModel, Printer};
use kirchhoff_dae::print::ExprPrinter;
use kirchhoff_dae::FlatDae;
use std::fmt::Write;

fn origin(cm: &CausalModel, dae: &FlatDae, eq: usize) -> String {
    let p = ExprPrinter::new(dae);
    let text = |i: usize| match dae.equations.get(i) {
        Some(e) => format!("{} = {}", p.to_string(&e.lhs), p.to_string(&e.rhs)),
        None => String::from("?"),
    };
    // An equation replaced by a combination that cancels derivatives is
    // named by the equations combined.
    let label = |i: usize| match cm.combined.iter().find(|c| c.first() == Some(&i)) {
        Some(c) => {
            let parts: Vec<String> = c.iter().map(|&k| text(k)).collect();
            format!("combination of {}", parts.join(" and "))
        }
        None => text(i),
    };
    if eq < dae.equations.len() {
        label(eq)
    } else {
        let k = eq - dae.equations.len();
        match (
            cm.differentiated.get(k),
            cm.derivative_orders.get(k).copied().unwrap_or(1),
        ) {
            (Some(_), 0) => String::from("a derivative variable of index reduction"),
            (Some(&i), 1) => format!("d/dt of {}", label(i)),
            (Some(&i), n) => format!("d^{n}/dt^{n} of {}", label(i)),
            (None, _) => String::from("?"),
        }
    }
}

/// States, algebraic unknowns, discrete values, eliminated variables, event
/// relations and counts.
pub fn dae_text(cm: &CausalModel, dae: &FlatDae) -> String {
    let ext = cm.extended_dae(dae);
    let dae: &FlatDae = &ext;
    let pr = Printer {
        dae,
        relations: &cm.relations,
    };
    let mut s = String::new();
    let n_explicit = cm.blocks.iter().filter(|b| matches!(b, Block::Explicit(_))).count();
    let _ = writeln!(s, "model {}", dae.name);
    let _ = writeln!(
        s,
        "counts: {} states, {} algebraic, {} discrete, {} relations, {} eliminated, {} equations ({} explicit, {} torn blocks)",
        cm.states.len(),
        cm.algebraics.len(),
        cm.discrete.len(),
        cm.relations.len(),
        cm.aliases.len(),
        cm.n_equations,
        n_explicit,
        cm.blocks.len() - n_explicit
    );
    let _ = writeln!(s, "states");
    for v in &cm.states {
        let st = &cm.starts[v.index()];
        let start = match &st.value {
            Some(e) => format!(" start {}{}", pr.print(e), if st.fixed { " fixed" } else { "" }),
            None => String::new(),
        };
        let _ = writeln!(s, "  {}{start}", dae.var(*v).name);
    }
    if !cm.dummy_states.is_empty() {
        let _ = writeln!(s, "dummy states (index reduction)");
        for v in &cm.dummy_states {
            let _ = writeln!(s, "  {}", dae.var(*v).name);
        }
    }
    if !cm.algebraics.is_empty() {
        let _ = writeln!(s, "algebraic");
        for u in &cm.algebraics {
            let _ = writeln!(s, "  {}", u.name(dae));
        }
    }
    if !cm.discrete.is_empty() {
        let _ = writeln!(s, "discrete");
        for v in &cm.discrete {
            let st = &cm.starts[v.index()];
            let start = st
                .value
                .as_ref()
                .map(|e| format!(" start {}", pr.print(e)))
                .unwrap_or_default();
            let _ = writeln!(s, "  {}{start}", dae.var(*v).name);
        }
    }
    if !cm.relations.is_empty() {
        let _ = writeln!(s, "relations");
        for r in &cm.relations {
            let _ = writeln!(s, "  {} {} {}", pr.print(&r.lhs), r.op.symbol(), pr.print(&r.rhs));
        }
    }
    if !cm.aliases.is_empty() {
        let _ = writeln!(s, "eliminated");
        for a in &cm.aliases {
            let rhs = match &a.target {
                AliasTarget::Var { var, negated } => {
                    format!("{}{}", if *negated { "-" } else { "" }, dae.var(*var).name)
                }
                AliasTarget::Value(e) => pr.print(e),
            };
            let _ = writeln!(s, "  {} = {rhs}", dae.var(a.var).name);
        }
    }
    if !cm.whens.is_empty() {
        let _ = writeln!(s, "when");
        for w in &cm.whens {
            let _ = writeln!(s, "  when {}", pr.print(&w.condition));
            for a in &w.actions {
                match a {
                    CAction::Assign { var, value } => {
                        let _ = writeln!(s, "    {} := {}", dae.var(*var).name, pr.print(value));
                    }
                    CAction::Reinit { var, value } => {
                        let _ = writeln!(s, "    reinit({}, {})", dae.var(*var).name, pr.print(value));
                    }
                }
            }
        }
    }
    s
}

/// Blocks in evaluation order with the equation each came from.
pub fn blt_text(cm: &CausalModel, dae: &FlatDae) -> String {
    let ext = cm.extended_dae(dae);
    let dae: &FlatDae = &ext;
    let pr = Printer {
        dae,
        relations: &cm.relations,
    };
    let mut s = String::new();
    for (i, b) in cm.blocks.iter().enumerate() {
        match b {
            Block::Explicit(a) => {
                let _ = writeln!(
                    s,
                    "{:>3}  {} := {}    <- {}",
                    i + 1,
                    a.unknown.name(dae),
                    pr.print(&a.value),
                    origin(cm, dae, a.equation)
                );
            }
            Block::Torn {
                tears,
                assigns,
                residuals,
            } => {
                let names: Vec<String> = tears.iter().map(|u| u.name(dae)).collect();
                let _ = writeln!(
                    s,
                    "{:>3}  torn {{{}}} residuals {}",
                    i + 1,
                    names.join(", "),
                    residuals.len()
                );
                for a in assigns {
                    let _ = writeln!(
                        s,
                        "       {} := {}    <- {}",
                        a.unknown.name(dae),
                        pr.print(&a.value),
                        origin(cm, dae, a.equation)
                    );
                }
                for r in residuals {
                    let _ = writeln!(
                        s,
                        "       0 = {}    <- {}",
                        pr.print(&r.expr),
                        origin(cm, dae, r.equation)
                    );
                }
            }
        }
    }
    s
}
