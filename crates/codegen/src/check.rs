//! Consistency of a compiled model read from outside (a saved file): every index the
//! evaluators follow is in range, and the derived programs are what the compiler derives
//! from the tape. The evaluators index without checks for speed, so a model that passes
//! here cannot make them panic; one that does not is refused when it is loaded.

use crate::model::{ActionTarget, CompiledModel, Hoist};
use crate::tape::{pure_operands, Op, TableMeta, Tape};

/// What the ops of a tape may refer to.
struct Bounds {
    n_y: usize,
    n_d: usize,
    n_p: usize,
    n_tables: usize,
    n_ext: usize,
    max_args: usize,
}

fn fail<T>(what: impl Into<String>) -> Result<T, String> {
    Err(what.into())
}

/// Every op reads only earlier slots (the tape is in evaluation order) and in-range inputs.
fn check_tape(name: &str, tape: &Tape, b: &Bounds, tables: &[TableMeta]) -> Result<(), String> {
    for (i, op) in tape.ops.iter().enumerate() {
        let slot = |s: u32| -> Result<(), String> {
            if (s as usize) < i {
                Ok(())
            } else {
                fail(format!("{name} op {i} reads slot {s}, not an earlier one"))
            }
        };
        let index = |what: &str, k: u32, n: usize| -> Result<(), String> {
            if (k as usize) < n {
                Ok(())
            } else {
                fail(format!("{name} op {i} reads {what} {k} of {n}"))
            }
        };
        // Arithmetic ops read only their operand slots; `pure_operands` lists them.
        let (operands, n) = pure_operands(*op);
        for &s in &operands[..n] {
            slot(s)?;
        }
        match *op {
            Op::Const(k) => index("constant", k, tape.consts.len())?,
            Op::Y(k) => index("y", k, b.n_y)?,
            Op::D(k) | Op::Pre(k) => index("d", k, b.n_d)?,
            Op::P(k) => index("parameter", k, b.n_p)?,
            Op::Time | Op::Initial => {}
            Op::Table(t, x, y) => {
                index("table", t, b.n_tables.min(tables.len()))?;
                slot(x)?;
                // The Jacobian builder follows `y` whenever it is set, even for a 1-D table.
                if tables[t as usize].two_d || y != u32::MAX {
                    slot(y)?;
                }
            }
            Op::Ext(e, start, n) => {
                index("external function", e, b.n_ext)?;
                if n as usize > b.max_args {
                    return fail(format!("{name} op {i} passes {n} arguments, more than {}", b.max_args));
                }
                let end = start as u64 + n as u64;
                if end > tape.ext_args.len() as u64 {
                    return fail(format!("{name} op {i} has arguments past the end of the list"));
                }
                for &s in &tape.ext_args[start as usize..end as usize] {
                    slot(s)?;
                }
            }
            // The arithmetic ops, checked above.
            _ => {}
        }
    }
    Ok(())
}

/// Each table's breakpoints and values lie inside the parameter vector.
fn check_tables(tables: &[TableMeta], n_p: usize) -> Result<(), String> {
    for m in tables {
        let within = |off: u32, len: u64| off as u64 + len <= n_p as u64;
        let values = if m.two_d {
            m.nx as u64 * m.ny as u64
        } else {
            m.nx as u64
        };
        let ok = m.nx >= 1
            && within(m.x_off, m.nx as u64)
            && within(m.v_off, values)
            && (!m.two_d || (m.ny >= 1 && within(m.y_off, m.ny as u64)));
        if !ok {
            return fail(format!("table `{}` lies outside the parameter vector", m.name));
        }
    }
    Ok(())
}

fn all_below(what: &str, xs: impl IntoIterator<Item = u32>, n: usize) -> Result<(), String> {
    match xs.into_iter().find(|&x| x as usize >= n) {
        Some(x) => fail(format!("{what} {x} is out of range (below {n} expected)")),
        None => Ok(()),
    }
}

impl CompiledModel {
    /// Checks that the model is internally consistent, as the compiler makes it; a model
    /// decoded from a file must pass before it is evaluated. Returns what is wrong.
    pub fn check_consistency(&self) -> Result<(), String> {
        let n_y = self.y_names.len();
        let n_d = self.n_d as usize;
        let n_p = self.params.defaults.len();
        let n_ops = self.tape.ops.len();
        let tables = &self.params.tables;
        for (what, len) in [
            ("differential flags", self.differential.len()),
            ("nominal values", self.nominal.len()),
            ("fixed flags", self.fixed.len()),
            ("rows", self.rows.len()),
            ("start values", self.start.y.len()),
        ] {
            if len != n_y {
                return fail(format!("{len} {what} for {n_y} unknowns"));
            }
        }
        if self.n_dvars as usize + self.relations.len() > n_d || self.start.d.len() > n_d {
            return fail("the discrete vector is shorter than its parts");
        }
        if self.d_names.len() != n_d {
            return fail(format!("{} names for {n_d} discrete values", self.d_names.len()));
        }
        if self.params.names.len() > n_p {
            return fail("more parameter names than parameters");
        }
        if self.output_names.len() != self.output_slots.len() {
            return fail("output names and slots differ in number");
        }
        let ends = [self.main_end, self.roots_end, self.outputs_end, self.events_end];
        if ends.windows(2).any(|w| w[0] > w[1]) || self.events_end as usize > n_ops {
            return fail("the tape's segments are out of order");
        }
        check_tables(tables, n_p)?;
        let main = Bounds {
            n_y,
            n_d,
            n_p,
            n_tables: tables.len(),
            n_ext: self.ext_names.len(),
            max_args: self.max_args.min(self.tape.ext_args.len()),
        };
        check_tape("tape", &self.tape, &main, tables)?;
        // Parameter and start tapes run without states, discrete values or externals.
        let p_only = Bounds {
            n_y: 0,
            n_d: 0,
            n_ext: 0,
            max_args: 0,
            ..main
        };
        let pp = &self.params;
        check_tape("parameter tape", &pp.tape, &p_only, tables)?;
        if pp.n_slots != pp.tape.ops.len() {
            return fail("the parameter tape's slot count differs from its length");
        }
        for &(param, from, to, slot) in &pp.segments {
            if param as usize >= pp.names.len() || from > to || to as usize > pp.n_slots || slot >= to {
                return fail(format!("parameter segment of parameter {param} is out of range"));
            }
        }
        check_tape("start tape", &self.start.tape, &p_only, tables)?;
        let n_start = self.start.tape.ops.len();
        all_below("start slot", self.start.y.iter().chain(&self.start.d).copied(), n_start)?;
        all_below("row slot", self.rows.iter().copied(), self.main_end as usize)?;
        all_below("output slot", self.output_slots.iter().copied(), n_ops)?;
        all_below("named slot", self.named_slots.iter().map(|s| s.0), n_ops)?;
        all_below(
            "named output",
            self.named_slots.iter().map(|s| s.1),
            self.output_names.len(),
        )?;
        all_below(
            "relation slot",
            self.relations.iter().flat_map(|r| [r.lhs, r.rhs]),
            self.roots_end as usize,
        )?;
        all_below("time table", self.time_tables.iter().copied(), tables.len())?;
        all_below(
            "external call",
            self.ext_calls.iter().map(|c| c.0),
            self.ext_names.len(),
        )?;
        for w in &self.whens {
            all_below("when condition", [w.cond], self.events_end as usize)?;
            all_below("when memory", [w.d_index], n_d)?;
            for (target, slot) in &w.actions {
                all_below("action value", [*slot], self.events_end as usize)?;
                match target {
                    ActionTarget::D(i) => all_below("action target d", [*i], n_d)?,
                    ActionTarget::Y(i) => all_below("action target y", [*i], n_y)?,
                }
            }
        }
        // The derived programs are exactly what the compiler derives from the tape.
        let rel_slots: Vec<u32> = self.relations.iter().flat_map(|r| [r.lhs, r.rhs]).collect();
        let root_ops = crate::tape::cone(&self.tape, &rel_slots);
        if !self.root_ops.is_empty() && self.root_ops != root_ops {
            return fail("the root functions' ops do not match the tape");
        }
        if let Some(h) = &self.hoist {
            let (only, keys) = crate::tape::param_only(&self.tape, self.main_end as usize);
            let want = Hoist {
                ops: (0..self.main_end).filter(|&i| only[i as usize]).collect(),
                keys,
                rest: (0..self.main_end).filter(|&i| !only[i as usize]).collect(),
                root_rest: root_ops
                    .iter()
                    .copied()
                    .filter(|&i| i >= self.main_end || !only[i as usize])
                    .collect(),
            };
            if *h != want {
                return fail("the hoisted parameter ops do not match the tape");
            }
        }
        let (jac, pattern) = crate::jac::build(&self.tape, self.main_end as usize, &self.rows, n_y);
        if jac != self.jac || pattern != self.pattern {
            return fail("the Jacobian program does not match the tape");
        }
        Ok(())
    }
}
