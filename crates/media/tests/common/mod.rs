//! Reads the CoolProp reference tables in tests/data.

use std::collections::HashMap;

/// One CSV file: column name → index, and the rows as text fields.
pub struct Table {
    pub cols: HashMap<String, usize>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn load(name: &str) -> Table {
        let path = format!("{}/tests/data/{name}", env!("CARGO_MANIFEST_DIR"));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
        let mut lines = text.lines().filter(|l| !l.starts_with('#') && !l.trim().is_empty());
        let head = lines.next().expect("header line");
        let cols = head.split(',').enumerate().map(|(i, c)| (c.to_string(), i)).collect();
        let rows = lines.map(|l| l.split(',').map(str::to_string).collect()).collect();
        Table { cols, rows }
    }

    pub fn get(&self, row: &[String], col: &str) -> f64 {
        row[self.cols[col]]
            .parse()
            .unwrap_or_else(|_| panic!("{col}: {}", row[self.cols[col]]))
    }
}
