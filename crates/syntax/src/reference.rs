//! The library reference: Markdown generated from a parsed library file, so
//! that the documentation of connectors and components is the file itself.
//!
//! Everything is printed in declaration order and values are quoted as
//! written in the file, so the output is deterministic and a committed copy
//! can be compared byte for byte with a fresh one.

use crate::doc::{Column, ComponentAst, ConnVarKind, ConnectorAst, FileAst, ForAst, TableAst, ValueAst, WhenAst};
use crate::expr::StatementAst;
use kirchhoff_dae::Span;
use std::fmt::Write;

/// The Markdown section of one library file: a `##` heading titled `title`,
/// the file's leading comment, then a `###` subsection per connector and per
/// component. `text` is the file's source and `ast` its parse.
pub fn file_reference(title: &str, text: &str, ast: &FileAst) -> String {
    let r = Ref { text };
    let mut out = String::new();
    let _ = writeln!(out, "## `{title}`\n");
    let intro = leading_comment(text);
    if !intro.is_empty() {
        let _ = writeln!(out, "{intro}\n");
    }
    if !ast.uses.is_empty() {
        let uses: Vec<String> = ast.uses.iter().map(|u| format!("`{}`", u.value)).collect();
        let _ = writeln!(out, "Uses: {}.\n", uses.join(", "));
    }
    let names = |it: &mut dyn Iterator<Item = &str>| -> String {
        it.map(|n| format!("[`{n}`](#{})", anchor(n)))
            .collect::<Vec<_>>()
            .join(", ")
    };
    if !ast.connectors.is_empty() {
        let _ = writeln!(
            out,
            "Connectors: {}.\n",
            names(&mut ast.connectors.iter().map(|c| c.name.name.as_str()))
        );
    }
    if !ast.components.is_empty() {
        let _ = writeln!(
            out,
            "Components: {}.\n",
            names(
                &mut ast
                    .components
                    .iter()
                    .filter_map(|c| c.name.as_ref().map(|n| n.name.as_str()))
            )
        );
    }
    for c in &ast.connectors {
        r.connector(&mut out, c);
    }
    for c in &ast.components {
        r.component(&mut out, c);
    }
    out
}

/// The anchor GitHub gives a heading made of one code span: the name in
/// lower case (identifiers contain only letters, digits and underscores).
pub fn anchor(name: &str) -> String {
    name.to_lowercase()
}

/// The comment block at the top of a file, without the `#` markers; blank
/// comment lines separate paragraphs.
fn leading_comment(text: &str) -> String {
    let mut lines = Vec::new();
    for line in text.lines() {
        let t = line.trim();
        let Some(rest) = t.strip_prefix('#') else { break };
        lines.push(rest.strip_prefix(' ').unwrap_or(rest).trim_end().to_string());
    }
    while lines.last().is_some_and(|l| l.is_empty()) {
        lines.pop();
    }
    lines.join("\n")
}

/// Escapes text for a Markdown table cell (one line, no column separators).
fn cell(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ").replace('|', "\\|")
}

/// Inline code for a table cell; an empty value prints as an empty cell.
fn code(s: &str) -> String {
    if s.is_empty() {
        String::new()
    } else {
        format!("`{}`", cell(s))
    }
}

struct Ref<'a> {
    text: &'a str,
}

impl Ref<'_> {
    /// The source text under a span, with the quotes of a TOML string removed
    /// (and its escapes resolved), so values read as they were written.
    fn src(&self, span: Span) -> String {
        let raw = self
            .text
            .get(span.start as usize..span.end as usize)
            .unwrap_or("")
            .trim();
        if raw.starts_with('"') || raw.starts_with('\'') {
            // The TOML parser resolves quoting and escapes for us.
            let doc = format!("v = {raw}");
            if let Ok(toml::Value::String(s)) = doc
                .parse::<toml::Table>()
                .map(|mut t| t.remove("v").unwrap_or(toml::Value::Boolean(false)))
            {
                return s.trim().to_string();
            }
        }
        raw.to_string()
    }

    fn value(&self, v: &ValueAst) -> String {
        match v {
            ValueAst::Number(_, span) | ValueAst::Bool(_, span) | ValueAst::Expr(_, span) => self.src(*span),
            ValueAst::WithUnit { value, unit, .. } => format!("{value} {}", unit.value),
        }
    }

    fn connector(&self, out: &mut String, c: &ConnectorAst) {
        let _ = writeln!(out, "### `{}`\n", c.name.name);
        let _ = writeln!(out, "Connector.");
        if let Some(cz) = &c.causality {
            let _ = writeln!(out, "Causality: {}.", cz.value);
        }
        if !c.doc.is_empty() {
            let _ = writeln!(out, "{}", c.doc.trim());
        }
        out.push('\n');
        let _ = writeln!(out, "| Variable | Kind | Unit | Nominal |\n|---|---|---|---|");
        for v in &c.vars {
            let kind = match v.kind {
                ConnVarKind::Potential => "potential",
                ConnVarKind::Flow => "flow",
                ConnVarKind::Stream => "stream",
                ConnVarKind::Signal => "signal",
            };
            let unit = v.unit.as_ref().map(|u| u.value.as_str()).unwrap_or("");
            let nominal = v.nominal.as_ref().map(|n| self.src(n.span)).unwrap_or_default();
            let _ = writeln!(
                out,
                "| `{}` | {kind} | {} | {} |",
                v.name.name,
                code(unit),
                code(&nominal)
            );
        }
        out.push('\n');
    }

    fn component(&self, out: &mut String, c: &ComponentAst) {
        let Some(name) = &c.name else { return };
        let _ = writeln!(out, "### `{}`\n", name.name);
        if !c.doc.is_empty() {
            let _ = writeln!(out, "{}\n", c.doc.trim());
        }
        if !c.extends.is_empty() {
            let e: Vec<String> = c
                .extends
                .iter()
                .map(|x| format!("[`{}`](#{})", x.name, anchor(&x.name)))
                .collect();
            let _ = writeln!(out, "Extends {}.\n", e.join(", "));
        }
        if !c.ports.is_empty() {
            let _ = writeln!(
                out,
                "**Ports**\n\n| Port | Type | Units | Description |\n|---|---|---|---|"
            );
            for p in &c.ports {
                let mut ty = format!("[`{}`](#{})", p.ty.name, anchor(&p.ty.name));
                if let Some(d) = &p.direction {
                    let _ = write!(ty, " ({})", d.value);
                }
                let units: Vec<String> = p
                    .units
                    .iter()
                    .map(|(v, u)| format!("`{}`: `{}`", v.name, u.value))
                    .collect();
                let _ = writeln!(
                    out,
                    "| `{}` | {ty} | {} | {} |",
                    p.name.name,
                    units.join(", "),
                    cell(&p.doc)
                );
            }
            out.push('\n');
        }
        if !c.parameters.is_empty() {
            let _ = writeln!(
                out,
                "**Parameters**\n\n| Parameter | Unit | Default | Description |\n|---|---|---|---|"
            );
            for p in &c.parameters {
                let unit = p.unit.as_ref().map(|u| u.value.as_str()).unwrap_or("");
                let default = p.default.as_ref().map(|v| self.value(v)).unwrap_or_default();
                let mut doc = cell(&p.doc);
                if p.structural {
                    doc = format!("(structural) {doc}").trim_end().to_string();
                }
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {doc} |",
                    p.name.name,
                    code(unit),
                    code(&default)
                );
            }
            out.push('\n');
        }
        if !c.inputs.is_empty() {
            let _ = writeln!(
                out,
                "**Inputs**\n\n| Input | Unit | Default | Description |\n|---|---|---|---|"
            );
            for p in &c.inputs {
                let unit = p.unit.as_ref().map(|u| u.value.as_str()).unwrap_or("");
                let mut default = p.default.as_ref().map(|v| self.value(v)).unwrap_or_default();
                if let Some(t) = &p.table {
                    default = format!("table {}", t.value);
                }
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {} |",
                    p.name.name,
                    code(unit),
                    code(&default),
                    cell(&p.doc)
                );
            }
            out.push('\n');
        }
        for (title, vars) in [("Variables", &c.variables), ("Discrete variables", &c.discrete)] {
            if vars.is_empty() {
                continue;
            }
            let _ = writeln!(
                out,
                "**{title}**\n\n| Variable | Unit | Start | Description |\n|---|---|---|---|"
            );
            for v in vars {
                let unit = v.unit.as_ref().map(|u| u.value.as_str()).unwrap_or("");
                let mut start = v.start.as_ref().map(|s| code(&self.value(s))).unwrap_or_default();
                if v.fixed == Some(true) {
                    start.push_str(" (fixed)");
                }
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {} |",
                    v.name.name,
                    code(unit),
                    start.trim(),
                    cell(&v.doc)
                );
            }
            out.push('\n');
        }
        if !c.tables.is_empty() {
            let _ = writeln!(
                out,
                "**Tables**\n\n| Table | Shape | Argument units | Unit | Description |\n|---|---|---|---|---|"
            );
            for t in &c.tables {
                let args: Vec<String> = t.arg_units.iter().map(|u| format!("`{}`", u.value)).collect();
                let unit = t.unit.as_ref().map(|u| u.value.as_str()).unwrap_or("");
                let _ = writeln!(
                    out,
                    "| `{}` | {} | {} | {} | {} |",
                    t.name.name,
                    table_shape(t),
                    args.join(", "),
                    code(unit),
                    cell(&t.doc)
                );
            }
            out.push('\n');
        }
        if !c.instances.is_empty() {
            let _ = writeln!(out, "**Instances**\n\n| Instance | Type | Settings |\n|---|---|---|");
            for i in &c.instances {
                let mut ty = format!("[`{}`](#{})", i.ty.name, anchor(&i.ty.name));
                if let Some(n) = &i.count {
                    let _ = write!(ty, " × `{}`", cell(&self.value(n)));
                }
                let settings: Vec<String> = i
                    .overrides
                    .iter()
                    .map(|o| {
                        let target = match &o.attr {
                            Some(a) => format!("{}.{}", o.target.name, a.name),
                            None => o.target.name.clone(),
                        };
                        format!("`{target} = {}`", cell(&self.value(&o.value)))
                    })
                    .collect();
                let _ = writeln!(out, "| `{}` | {ty} | {} |", i.name.name, settings.join(", "));
            }
            out.push('\n');
        }
        let mut body = String::new();
        self.body(&mut body, c, "");
        if !body.is_empty() {
            let _ = writeln!(out, "**Equations**\n\n```text\n{body}```\n");
        }
    }

    /// Connections, equations, `for` blocks and `when` clauses as written.
    fn body(&self, out: &mut String, c: &ComponentAst, indent: &str) {
        for k in &c.connects {
            let ends: Vec<String> = k.ends.iter().map(|e| self.src(e.span)).collect();
            let _ = writeln!(out, "{indent}connect({})", ends.join(", "));
        }
        for e in &c.equations {
            self.lines(out, &self.src(e.span), indent);
        }
        for f in &c.fors {
            self.for_block(out, f, indent);
        }
        for w in &c.whens {
            self.when_block(out, w, indent);
        }
    }

    fn for_block(&self, out: &mut String, f: &ForAst, indent: &str) {
        let _ = writeln!(out, "{indent}for {}:", self.src(f.range.span));
        let inner = format!("{indent}    ");
        for k in &f.connects {
            let ends: Vec<String> = k.ends.iter().map(|e| self.src(e.span)).collect();
            let _ = writeln!(out, "{inner}connect({})", ends.join(", "));
        }
        for e in &f.equations {
            self.lines(out, &self.src(e.span), &inner);
        }
        for g in &f.fors {
            self.for_block(out, g, &inner);
        }
        for w in &f.whens {
            self.when_block(out, w, &inner);
        }
    }

    fn when_block(&self, out: &mut String, w: &WhenAst, indent: &str) {
        let _ = writeln!(out, "{indent}when {}:", self.src(w.condition.span));
        let inner = format!("{indent}    ");
        for a in &w.actions {
            let span = match a {
                StatementAst::Assign { span, .. } | StatementAst::Reinit { span, .. } => *span,
            };
            self.lines(out, &self.src(span), &inner);
        }
    }

    /// Writes possibly multi-line text with every line indented.
    fn lines(&self, out: &mut String, text: &str, indent: &str) {
        for l in text.lines() {
            let _ = writeln!(out, "{indent}{}", l.trim_end());
        }
    }
}

/// A table's size: points per axis, or the CSV file it is read from.
fn table_shape(t: &TableAst) -> String {
    let len = |c: &Option<Column>| match c {
        Some(Column::Numbers(v, _)) => Some(v.len()),
        _ => None,
    };
    if let Some(csv) = &t.csv {
        return format!("from `{}`", csv.value);
    }
    match (&t.values, len(&t.x), len(&t.y)) {
        (Some(Column::Matrix(m, _)), _, _) => {
            let cols = m.first().map(|r| r.len()).unwrap_or(0);
            format!("{} × {}", m.len(), cols)
        }
        (_, Some(nx), None) => format!("{nx} points"),
        (_, Some(nx), Some(ny)) => format!("{nx} × {ny}"),
        _ => String::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::parse_file;

    const LIB: &str = r#"# A small library.
#
# Second paragraph.

[kirchhoff]
version = 1

[connectors.Pin]
doc = "Electrical pin."
potential.v = { unit = "V" }
flow.i = { unit = "A", nominal = 2.0 }

[components.Resistor]
doc = "Ohm's law | linear."
ports.p = "Pin"
ports.n = "Pin"
parameters.R = { unit = "Ohm", default = 100.0, doc = "Resistance | in ohms." }
variables.i = { unit = "A", start = 'R / 1000', doc = "Current." }
equations = [
  'p.v - n.v = R * (i + 0)',
  "p.i = i",
  'n.i = -i',
]

[[components.Resistor.when]]
condition = 'i > 1'
do = ['reinit(i, 0)']
"#;

    #[test]
    fn renders_sections_in_declaration_order() {
        let (ast, diags) = parse_file(0, LIB);
        assert!(diags.is_empty(), "{diags:?}");
        let md = file_reference("lib.toml", LIB, &ast);
        assert!(
            md.starts_with("## `lib.toml`\n\nA small library.\n\nSecond paragraph.\n\n"),
            "{md}"
        );
        assert!(md.contains("| `i` | flow | `A` | `2.0` |"), "{md}");
        assert!(
            md.contains("| `R` | `Ohm` | `100.0` | Resistance \\| in ohms. |"),
            "{md}"
        );
        assert!(md.contains("| `i` | `A` | `R / 1000` | Current. |"), "{md}");
        assert!(md.contains("\n\nOhm's law | linear.\n\n"), "{md}");
        // Parentheses survive because equations are quoted from the source.
        assert!(
            md.contains("```text\np.v - n.v = R * (i + 0)\np.i = i\nn.i = -i\nwhen i > 1:\n    reinit(i, 0)\n```"),
            "{md}"
        );
        let pin = md.find("### `Pin`").unwrap();
        let res = md.find("### `Resistor`").unwrap();
        assert!(pin < res);
    }
}
