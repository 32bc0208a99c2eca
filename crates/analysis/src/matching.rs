//! Maximum bipartite matching (Hopcroft–Karp, iterative) and the
//! Dulmage–Mendelsohn style reachability used to name culprit sets.

pub const NONE: u32 = u32::MAX;

/// A bipartite graph in CSR form: rows are equations, columns unknowns.
pub struct Bipartite {
    pub n_rows: usize,
    pub n_cols: usize,
    pub row_ptr: Vec<u32>,
    pub cols: Vec<u32>,
}

impl Bipartite {
    pub fn row(&self, r: usize) -> &[u32] {
        &self.cols[self.row_ptr[r] as usize..self.row_ptr[r + 1] as usize]
    }

    /// The transposed graph (columns to rows).
    pub fn transpose(&self) -> Bipartite {
        let mut count = vec![0u32; self.n_cols + 1];
        for &c in &self.cols {
            count[c as usize + 1] += 1;
        }
        for i in 0..self.n_cols {
            count[i + 1] += count[i];
        }
        let mut next = count.clone();
        let mut rows = vec![0u32; self.cols.len()];
        for r in 0..self.n_rows {
            for &c in self.row(r) {
                rows[next[c as usize] as usize] = r as u32;
                next[c as usize] += 1;
            }
        }
        Bipartite {
            n_rows: self.n_cols,
            n_cols: self.n_rows,
            row_ptr: count,
            cols: rows,
        }
    }
}

/// Returns `(row_match, col_match)`, `NONE` where unmatched.
#[allow(clippy::needless_range_loop)] // rows index both match arrays
pub fn hopcroft_karp(g: &Bipartite) -> (Vec<u32>, Vec<u32>) {
    let (nr, nc) = (g.n_rows, g.n_cols);
    let mut mr = vec![NONE; nr];
    let mut mc = vec![NONE; nc];
    // A cheap greedy start matches most rows of sparse models at once.
    for r in 0..nr {
        for &c in g.row(r) {
            if mc[c as usize] == NONE {
                mc[c as usize] = r as u32;
                mr[r] = c;
                break;
            }
        }
    }
    let mut dist = vec![u32::MAX; nr];
    let mut queue = Vec::with_capacity(nr);
    let mut it = vec![0u32; nr];
    let mut stack: Vec<u32> = Vec::new();
    loop {
        // BFS layers from the free rows.
        queue.clear();
        for r in 0..nr {
            if mr[r] == NONE {
                dist[r] = 0;
                queue.push(r as u32);
            } else {
                dist[r] = u32::MAX;
            }
        }
        let mut found = false;
        let mut head = 0;
        while head < queue.len() {
            let r = queue[head] as usize;
            head += 1;
            for &c in g.row(r) {
                let r2 = mc[c as usize];
                if r2 == NONE {
                    found = true;
                } else if dist[r2 as usize] == u32::MAX {
                    dist[r2 as usize] = dist[r] + 1;
                    queue.push(r2);
                }
            }
        }
        if !found {
            break;
        }
        // Layered DFS from each free row, iteratively.
        it.copy_from_slice(&g.row_ptr[..nr]);
        for start in 0..nr {
            if mr[start] != NONE {
                continue;
            }
            stack.clear();
            stack.push(start as u32);
            let mut augmented = false;
            while let Some(&r) = stack.last() {
                let r = r as usize;
                let end = g.row_ptr[r + 1];
                let mut advanced = false;
                while it[r] < end {
                    let c = g.cols[it[r] as usize] as usize;
                    it[r] += 1;
                    let r2 = mc[c];
                    if r2 == NONE {
                        // Augment along the stack: each row takes the column
                        // its successor was reached through.
                        let mut col = c as u32;
                        for &sr in stack.iter().rev() {
                            let prev = mr[sr as usize];
                            mr[sr as usize] = col;
                            mc[col as usize] = sr;
                            col = prev;
                        }
                        augmented = true;
                        break;
                    } else if dist[r2 as usize] == dist[r] + 1 {
                        stack.push(r2);
                        advanced = true;
                        break;
                    }
                }
                if augmented {
                    break;
                }
                if !advanced {
                    dist[r] = u32::MAX;
                    stack.pop();
                }
            }
        }
    }
    (mr, mc)
}

/// Rows and columns reachable by alternating paths from the free columns:
/// the under-determined part.
pub fn under_determined(g: &Bipartite, gt: &Bipartite, mr: &[u32], mc: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let _ = mr;
    let mut seen_c = vec![false; g.n_cols];
    let mut seen_r = vec![false; g.n_rows];
    let mut queue: Vec<u32> = (0..g.n_cols as u32).filter(|&c| mc[c as usize] == NONE).collect();
    for &c in &queue {
        seen_c[c as usize] = true;
    }
    let mut head = 0;
    while head < queue.len() {
        let c = queue[head] as usize;
        head += 1;
        for &r in gt.row(c) {
            if !seen_r[r as usize] {
                seen_r[r as usize] = true;
                let c2 = mr[r as usize];
                if c2 != NONE && !seen_c[c2 as usize] {
                    seen_c[c2 as usize] = true;
                    queue.push(c2);
                }
            }
        }
    }
    let cols = (0..g.n_cols as u32).filter(|&c| seen_c[c as usize]).collect();
    let rows = (0..g.n_rows as u32).filter(|&r| seen_r[r as usize]).collect();
    (rows, cols)
}

/// Rows and columns reachable by alternating paths from the free rows `from`:
/// the over-determined part they belong to.
pub fn over_determined(g: &Bipartite, mc: &[u32], from: &[u32]) -> (Vec<u32>, Vec<u32>) {
    let mut seen_c = vec![false; g.n_cols];
    let mut seen_r = vec![false; g.n_rows];
    let mut queue: Vec<u32> = from.to_vec();
    for &r in &queue {
        seen_r[r as usize] = true;
    }
    let mut head = 0;
    while head < queue.len() {
        let r = queue[head] as usize;
        head += 1;
        for &c in g.row(r) {
            if !seen_c[c as usize] {
                seen_c[c as usize] = true;
                let r2 = mc[c as usize];
                if r2 != NONE && !seen_r[r2 as usize] {
                    seen_r[r2 as usize] = true;
                    queue.push(r2);
                }
            }
        }
    }
    let cols = (0..g.n_cols as u32).filter(|&c| seen_c[c as usize]).collect();
    let rows = (0..g.n_rows as u32).filter(|&r| seen_r[r as usize]).collect();
    (rows, cols)
}
