//! The one CSV codec of the run directory: a file is read through its header, so a column is
//! found by its name (a column added later does not shift the others, and a file without a
//! column a reader needs is refused naming it), and every bad cell is named by file, line and
//! column. `trials.csv` and `ground_truth.csv` read their fixed columns through [`Columns`];
//! `wear.csv`, whose columns follow its row's serde type, reads every named cell
//! ([`Row::named`]). Cells hold no commas or quotes (numbers, `none`, kebab-case names), so a
//! line is split at its commas.

use std::path::{Path, PathBuf};

/// Why a CSV file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum CsvError {
    /// The file.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A column a reader needs is missing from the header.
    #[error("{path}: no column {column} in the header")]
    MissingColumn {
        /// The file.
        path: PathBuf,
        /// The column.
        column: String,
    },
    /// A cell is not a number.
    #[error("{path}:{line}: column {column}: {value:?} is not a number")]
    BadCell {
        /// The file.
        path: PathBuf,
        /// The line, from 1.
        line: usize,
        /// The column.
        column: String,
        /// What it held.
        value: String,
    },
    /// A row is not what its type needs (a cell missing, or of the wrong kind).
    #[error("{path}:{line}: {reason}")]
    BadRow {
        /// The file.
        path: PathBuf,
        /// The line, from 1.
        line: usize,
        /// What is wrong.
        reason: String,
    },
}

/// A file's text, split into its header and its rows.
#[derive(Debug)]
pub struct Table<'t> {
    path: PathBuf,
    head: Vec<&'t str>,
    body: Vec<(usize, &'t str)>,
}

/// The positions of the columns a reader needs, in the reader's order.
#[derive(Debug, Clone)]
pub struct Columns {
    names: Vec<String>,
    at: Vec<usize>,
}

/// One row of a [`Table`].
#[derive(Debug)]
pub struct Row<'a> {
    path: &'a Path,
    head: &'a [&'a str],
    line: usize,
    cells: Vec<&'a str>,
}

/// Read `path`'s text.
pub fn read(path: &Path) -> Result<String, CsvError> {
    std::fs::read_to_string(path).map_err(|source| CsvError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// A whole file: the header line of `columns`, then each row's cells, comma-separated.
pub fn write<S: AsRef<str>>(columns: &[S], rows: impl IntoIterator<Item = Vec<String>>) -> String {
    let mut text = columns
        .iter()
        .map(AsRef::as_ref)
        .collect::<Vec<_>>()
        .join(",");
    text.push('\n');
    for cells in rows {
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    text
}

impl<'t> Table<'t> {
    /// Split `text` (read from `path`, which names it in errors); blank lines are skipped.
    pub fn parse(path: &Path, text: &'t str) -> Self {
        let mut lines = text.lines();
        let head = lines
            .next()
            .unwrap_or_default()
            .split(',')
            .map(str::trim)
            .collect();
        let body = lines
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
            .map(|(i, l)| (i + 2, l))
            .collect();
        Self {
            path: path.to_path_buf(),
            head,
            body,
        }
    }

    /// Whether the header has `name`.
    pub fn has(&self, name: &str) -> bool {
        self.head.contains(&name)
    }

    /// Where each of `names` is; the first missing one is an error naming it.
    pub fn columns<S: AsRef<str>>(&self, names: &[S]) -> Result<Columns, CsvError> {
        let at = names
            .iter()
            .map(|n| {
                self.head
                    .iter()
                    .position(|h| *h == n.as_ref())
                    .ok_or_else(|| CsvError::MissingColumn {
                        path: self.path.clone(),
                        column: n.as_ref().to_string(),
                    })
            })
            .collect::<Result<_, _>>()?;
        Ok(Columns {
            names: names.iter().map(|n| n.as_ref().to_string()).collect(),
            at,
        })
    }

    /// The rows, in file order.
    pub fn rows(&self) -> impl Iterator<Item = Row<'_>> {
        self.body.iter().map(|(line, text)| Row {
            path: &self.path,
            head: &self.head,
            line: *line,
            cells: text.split(',').map(str::trim).collect(),
        })
    }
}

impl Row<'_> {
    /// The line, from 1.
    pub fn line(&self) -> usize {
        self.line
    }

    /// The `k`-th of `cols`' cells (empty where the row is short).
    pub fn text(&self, cols: &Columns, k: usize) -> &str {
        self.cells.get(cols.at[k]).copied().unwrap_or("")
    }

    /// The `k`-th of `cols`' cells as a number.
    pub fn number(&self, cols: &Columns, k: usize) -> Result<f64, CsvError> {
        let cell = self.text(cols, k);
        cell.parse().map_err(|_| CsvError::BadCell {
            path: self.path.to_path_buf(),
            line: self.line,
            column: cols.names[k].clone(),
            value: cell.to_string(),
        })
    }

    /// Every cell that is filled, with its column's name.
    pub fn named(&self) -> impl Iterator<Item = (&str, &str)> {
        self.head
            .iter()
            .zip(&self.cells)
            .filter(|(_, c)| !c.is_empty())
            .map(|(h, c)| (*h, *c))
    }

    /// An error of this row.
    pub fn error(&self, reason: impl std::fmt::Display) -> CsvError {
        CsvError::BadRow {
            path: self.path.to_path_buf(),
            line: self.line,
            reason: reason.to_string(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn columns_are_found_by_name_and_bad_cells_named() {
        let text = "b,a\n2,1\n\nx,3\n";
        let t = Table::parse(Path::new("f.csv"), text);
        let cols = t.columns(&["a", "b"]).unwrap();
        let rows: Vec<Row<'_>> = t.rows().collect();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0].number(&cols, 0).unwrap(), 1.0);
        assert_eq!(rows[0].number(&cols, 1).unwrap(), 2.0);
        assert_eq!(rows[1].line(), 4);
        let e = rows[1].number(&cols, 1).unwrap_err();
        assert_eq!(e.to_string(), "f.csv:4: column b: \"x\" is not a number");
        let e = t.columns(&["c"]).unwrap_err();
        assert_eq!(e.to_string(), "f.csv: no column c in the header");
        assert_eq!(
            write(&["a", "b"], [vec!["1".into(), "2".into()]]),
            "a,b\n1,2\n"
        );
    }
}
