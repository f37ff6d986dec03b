//! The column batches of the time series: the rows of every entity of one [`Table`] held until
//! they are sent together with `send_columns` (one chunk per entity and batch), and their
//! legends, logged once, statically.

use rerun::{RecordingStream, TimeColumn};

use crate::error::{BridgeError, rr};
use crate::rates::Due;
use crate::series::Table;

/// Rows a batch holds before it is sent (10 s of a 200 Hz loop): every chunk carries its own
/// schema (about 1 kB), so bigger chunks make a smaller file.
pub(crate) const BATCH_ROWS: usize = 2000;

/// The rows of one entity waiting to be sent as columns.
#[derive(Debug, Default)]
struct Columns {
    ticks: Vec<i64>,
    times_ns: Vec<i64>,
    /// Row-major: one value per series of the group, row after row.
    values: Vec<f64>,
}

impl Columns {
    fn clear(&mut self) {
        self.ticks.clear();
        self.times_ns.clear();
        self.values.clear();
    }
}

/// Rows waiting to be sent, for every entity of one table.
pub(crate) struct Batch<T> {
    table: Table<T>,
    columns: Vec<Columns>,
    /// Samples pushed since the last send.
    pub(crate) rows: usize,
}

impl<T> Batch<T> {
    pub(crate) fn new(table: Table<T>) -> Self {
        let columns = table.groups.iter().map(|_| Columns::default()).collect();
        Self {
            table,
            columns,
            rows: 0,
        }
    }

    pub(crate) fn push(&mut self, sample: &T, tick: Option<i64>, time_us: u64, due: Due) {
        for (group, cols) in self.table.groups.iter().zip(&mut self.columns) {
            if !group.takes(sample) || !due.takes(group.rate) {
                continue;
            }
            if let Some(t) = tick {
                cols.ticks.push(t);
            }
            cols.times_ns.push(time_us as i64 * 1000);
            cols.values
                .extend(group.series.iter().map(|s| s.value(sample)));
        }
        self.rows += 1;
    }

    /// Send every entity's rows as columns (the `tick` timeline only for rows that have one).
    pub(crate) fn send(&mut self, rec: &RecordingStream) -> Result<(), BridgeError> {
        for (group, cols) in self.table.groups.iter().zip(&mut self.columns) {
            let rows = cols.times_ns.len();
            if rows == 0 {
                continue;
            }
            let mut times = vec![TimeColumn::new_duration_nanos(
                "device_time",
                cols.times_ns.iter().copied(),
            )];
            if cols.ticks.len() == rows {
                times.push(TimeColumn::new_sequence("tick", cols.ticks.iter().copied()));
            }
            let n = group.series.len();
            rec.send_columns(
                group.entity,
                times,
                rerun::Scalars::update_fields()
                    .with_scalars(cols.values.iter().copied())
                    .columns(std::iter::repeat_n(n, rows))
                    .map_err(rr)?,
            )
            .map_err(rr)?;
            cols.clear();
        }
        self.rows = 0;
        Ok(())
    }

    /// The legend of every entity, once, statically.
    pub(crate) fn log_names(&self, rec: &RecordingStream) -> Result<(), BridgeError> {
        for group in &self.table.groups {
            rec.log_static(
                group.entity,
                &rerun::SeriesLines::new().with_names(group.series.iter().map(|s| s.name.clone())),
            )
            .map_err(rr)?;
        }
        Ok(())
    }
}
