//! The CSV reader of `tables.*.csv`, shared with run-time tools that replace
//! a table's data (`kirchhoff simulate --set-table`), so that both read the
//! same format: `#` comments and blank lines skipped, a header line, then
//! numbers.

use std::path::Path;

/// A parsed CSV file: header and numeric columns.
pub struct Csv {
    pub header: Vec<String>,
    /// One vector per header cell, in header order.
    pub columns: Vec<Vec<f64>>,
    /// The 1-based line of each data row, for messages about a row.
    pub lines: Vec<usize>,
}

/// Why a CSV file was rejected; `line` and `column` are 1-based, both 0 when
/// the file could not be read at all.
#[derive(Clone, Debug, PartialEq)]
pub struct CsvError {
    pub line: usize,
    pub column: usize,
    pub message: String,
}

impl std::fmt::Display for CsvError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.line == 0 {
            write!(f, "{}", self.message)
        } else {
            write!(f, "line {}, column {}: {}", self.line, self.column, self.message)
        }
    }
}

/// Reads a CSV file of numbers under a header line.
pub fn read_csv(path: &Path) -> Result<Csv, CsvError> {
    let text = std::fs::read_to_string(path).map_err(|e| CsvError {
        line: 0,
        column: 0,
        message: e.to_string(),
    })?;
    parse_csv(&text)
}

/// Parses CSV text (see [`read_csv`]).
pub fn parse_csv(text: &str) -> Result<Csv, CsvError> {
    let mut header: Option<Vec<String>> = None;
    let mut columns: Vec<Vec<f64>> = Vec::new();
    let mut lines = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let l = line.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        // Cells with the 1-based column (in characters) where each starts.
        let mut cells: Vec<(&str, usize)> = Vec::new();
        let mut start = 0;
        for part in line.split(',') {
            let lead = part.len() - part.trim_start().len();
            cells.push((part.trim(), line[..start + lead].chars().count() + 1));
            start += part.len() + 1;
        }
        match &header {
            None => {
                columns = vec![Vec::new(); cells.len()];
                header = Some(cells.iter().map(|(s, _)| s.trim_matches('"').to_string()).collect());
            }
            Some(h) => {
                if cells.len() != h.len() {
                    return Err(CsvError {
                        line: ln + 1,
                        column: 1,
                        message: format!("{} cells, the header has {}", cells.len(), h.len()),
                    });
                }
                for (i, (c, col)) in cells.iter().enumerate() {
                    let v: f64 = c.parse().map_err(|_| CsvError {
                        line: ln + 1,
                        column: *col,
                        message: format!("`{c}` is not a number"),
                    })?;
                    columns[i].push(v);
                }
                lines.push(ln + 1);
            }
        }
    }
    let header = header.ok_or_else(|| CsvError {
        line: 0,
        column: 0,
        message: "the file has no header line".to_string(),
    })?;
    Ok(Csv { header, columns, lines })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_name_line_and_column() {
        let e = parse_csv("# c\nt, v\n0, 1\n1,  x\n").err().expect("a bad cell");
        assert_eq!((e.line, e.column), (4, 5), "{e}");
        let c = parse_csv("t,v\n\n0,1\n2,3\n").expect("valid");
        assert_eq!(c.lines, vec![3, 4]);
        assert_eq!(c.columns[1], vec![1.0, 3.0]);
    }
}
