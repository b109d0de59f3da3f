//! Recorded tip tracks as CSV, for `hmmarl tracker replay` (format specified in the README).
//!
//! Parsing takes text, not a path, so it is testable without files; errors name the line (1-based)
//! and column. Each line that is not a comment is one CSV record, split by the `csv` crate and
//! typed by serde. The lines are numbered here, not by the csv reader: csv 1.4's record positions
//! leave out the comment and blank lines it skips (a record after one `#` line reports the
//! comment's line and byte), so its line numbers are wrong in exactly the files this format allows.

use crate::messages::POINTS_PER_DEVICE;
use crate::values::DevicePoints;

/// The header line every replay file starts with (after `#` comment lines).
pub const HEADER: &str = "t_s,gw_x0_mm,gw_y0_mm,gw_x1_mm,gw_y1_mm,gw_x2_mm,gw_y2_mm,gw_confidence,\
cath_x0_mm,cath_y0_mm,cath_x1_mm,cath_y1_mm,cath_x2_mm,cath_y2_mm,cath_confidence";

const COLUMNS: usize = 15;

/// One recorded frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayRow {
    /// Time of the frame since the start of the recording, s (non-decreasing).
    pub t_s: f64,
    /// Guidewire points.
    pub guidewire: DevicePoints,
    /// Catheter points.
    pub catheter: DevicePoints,
}

/// What is wrong with a replay file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvError {
    /// No header line.
    #[error("line {line}: expected the header {HEADER:?}, found {found:?}")]
    BadHeader {
        /// Line number.
        line: usize,
        /// What was there.
        found: String,
    },
    /// Wrong number of columns.
    #[error("line {line}: expected {COLUMNS} columns, found {found}")]
    ColumnCount {
        /// Line number.
        line: usize,
        /// Columns found.
        found: usize,
    },
    /// A cell is not a number (or not finite).
    #[error("line {line}, column {column}: {value:?} is not a finite number")]
    NotANumber {
        /// Line number.
        line: usize,
        /// Column name.
        column: &'static str,
        /// The cell.
        value: String,
    },
    /// Only one coordinate of a point is given.
    #[error("line {line}, column {column}: a point needs both x and y, or neither")]
    HalfPoint {
        /// Line number.
        line: usize,
        /// Column name of the x coordinate.
        column: &'static str,
    },
    /// A point is given after a missing one (points are tip first).
    #[error("line {line}, column {column}: point given after a missing one (tip first)")]
    PointAfterGap {
        /// Line number.
        line: usize,
        /// Column name of the x coordinate.
        column: &'static str,
    },
    /// Time is negative or goes backwards.
    #[error("line {line}: t_s = {t_s} is negative or before the previous row ({previous})")]
    TimeBackwards {
        /// Line number.
        line: usize,
        /// This row's time.
        t_s: f64,
        /// The previous row's time.
        previous: f64,
    },
    /// No data row.
    #[error("no data rows after the header")]
    Empty,
    /// A line the csv reader cannot read as one record.
    #[error("line {line}: {problem}")]
    Malformed {
        /// Line number.
        line: usize,
        /// What the csv reader found.
        problem: String,
    },
}

fn column_names() -> Vec<&'static str> {
    HEADER.split(',').collect()
}

/// One device's cells as serde reads them: three points (x, y; both empty for a missing point)
/// and the confidence.
type DeviceCells = ([Option<f64>; 2 * POINTS_PER_DEVICE], f64);

/// A data row's cells in header order.
type RowCells = (f64, DeviceCells, DeviceCells);

/// Splits one line into its CSV cells (trimmed; quotes allowed). A line the csv reader reads as
/// several records (a lone carriage return inside it) is malformed.
fn cells_of(line: usize, text: &str) -> Result<csv::StringRecord, CsvError> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let malformed = |problem: String| CsvError::Malformed { line, problem };
    let mut record = csv::StringRecord::new();
    let mut rest = csv::StringRecord::new();
    reader
        .read_record(&mut record)
        .map_err(|err| malformed(err.to_string()))?;
    if reader
        .read_record(&mut rest)
        .map_err(|err| malformed(err.to_string()))?
    {
        return Err(malformed(
            "the line holds more than one record (a carriage return inside it)".to_owned(),
        ));
    }
    Ok(record)
}

fn finite(line: usize, column: &'static str, value: f64, cell: &str) -> Result<f64, CsvError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(CsvError::NotANumber {
            line,
            column,
            value: cell.to_owned(),
        })
    }
}

/// The device's points (tip first, no point after a missing one) from its cells, whose column
/// names are `names` and raw text `raw`.
fn device(
    line: usize,
    names: &[&'static str],
    raw: &[&str],
    (coordinates, confidence): DeviceCells,
) -> Result<DevicePoints, CsvError> {
    let mut points = Vec::with_capacity(POINTS_PER_DEVICE);
    let mut gap = false;
    for i in 0..POINTS_PER_DEVICE {
        let column = names[2 * i];
        match (coordinates[2 * i], coordinates[2 * i + 1]) {
            (None, None) => gap = true,
            (Some(x), Some(y)) => {
                if gap {
                    return Err(CsvError::PointAfterGap { line, column });
                }
                let x = finite(line, column, x, raw[2 * i])? as f32;
                let y = finite(line, names[2 * i + 1], y, raw[2 * i + 1])? as f32;
                points.push([x, y]);
            }
            _ => return Err(CsvError::HalfPoint { line, column }),
        }
    }
    let confidence = finite(line, names[6], confidence, raw[6])? as f32;
    // At most POINTS_PER_DEVICE points by construction.
    DevicePoints::new(&points, confidence).ok_or_else(|| CsvError::Malformed {
        line,
        problem: "too many points".to_owned(),
    })
}

/// Parses a replay file. Rows are checked for shape only; the values (image bounds, confidence
/// range) are checked by the receiver like any other sample.
pub fn parse_csv(text: &str) -> Result<Vec<ReplayRow>, CsvError> {
    let names = column_names();
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l))
        .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
    match lines.next() {
        Some((line, l)) => {
            let header = cells_of(line, l)?;
            if !header.iter().eq(names.iter().copied()) {
                return Err(CsvError::BadHeader {
                    line,
                    found: l.to_owned(),
                });
            }
        }
        None => {
            return Err(CsvError::BadHeader {
                line: 1,
                found: String::new(),
            });
        }
    }
    let mut rows = Vec::new();
    let mut previous = 0.0_f64;
    for (line, l) in lines {
        let record = cells_of(line, l)?;
        if record.len() != COLUMNS {
            return Err(CsvError::ColumnCount {
                line,
                found: record.len(),
            });
        }
        let raw: Vec<&str> = record.iter().collect();
        let (t_s, guidewire, catheter): RowCells = record.deserialize(None).map_err(|err| {
            // The only cells serde can fail on are numbers (the count is checked above).
            let field = match err.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.field(),
                _ => None,
            };
            match field
                .and_then(|f| usize::try_from(f).ok())
                .filter(|&f| f < COLUMNS)
            {
                Some(f) => CsvError::NotANumber {
                    line,
                    column: names[f],
                    value: raw[f].to_owned(),
                },
                None => CsvError::Malformed {
                    line,
                    problem: err.to_string(),
                },
            }
        })?;
        let t_s = finite(line, names[0], t_s, raw[0])?;
        if t_s < 0.0 || t_s < previous {
            return Err(CsvError::TimeBackwards {
                line,
                t_s,
                previous,
            });
        }
        previous = t_s;
        let guidewire = device(line, &names[1..8], &raw[1..8], guidewire)?;
        let catheter = device(line, &names[8..15], &raw[8..15], catheter)?;
        rows.push(ReplayRow {
            t_s,
            guidewire,
            catheter,
        });
    }
    if rows.is_empty() {
        return Err(CsvError::Empty);
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(rows: &[&str]) -> String {
        let mut s = format!("# recorded in vitro\n{HEADER}\n");
        for r in rows {
            s.push_str(r);
            s.push('\n');
        }
        s
    }

    #[test]
    fn parses_points_and_missing_points() {
        let rows = parse_csv(&file(&[
            "0.0,10,20,11,21,12,22,0.9,30,40,,,,,0.5",
            "0.04,10.5,20.5,,,,,0.8,,,,,,,0",
        ]))
        .unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(
            rows[0].guidewire.points_mm(),
            &[[10.0, 20.0], [11.0, 21.0], [12.0, 22.0]]
        );
        assert_eq!(rows[0].catheter.points_mm(), &[[30.0, 40.0]]);
        assert_eq!(rows[1].t_s, 0.04);
        assert_eq!(rows[1].guidewire.tip_mm(), Some([10.5, 20.5]));
        assert!(rows[1].catheter.points_mm().is_empty());
    }

    #[test]
    fn cells_may_be_quoted_and_spaced_and_the_header_too() {
        let text = format!(
            "{}\n\"0.5\", 10 ,20,,,,,0.9,,,,,,,0\n",
            HEADER.replace(',', ", ")
        );
        let rows = parse_csv(&text).unwrap();
        assert_eq!(rows[0].t_s, 0.5);
        assert_eq!(rows[0].guidewire.points_mm(), &[[10.0, 20.0]]);
    }

    /// Why the lines are numbered here: csv 1.4 gives a record after skipped comment and blank
    /// lines the position where the skipped lines start. If this fails, its positions are right.
    #[test]
    fn the_csv_reader_does_not_count_skipped_lines() {
        let text = "1,2\n# comment\n\n3,4\n";
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .comment(Some(b'#'))
            .from_reader(text.as_bytes());
        let positions: Vec<(u64, u64)> = reader
            .records()
            .map(|r| {
                let p = r.unwrap().position().unwrap().clone();
                (p.line(), p.byte())
            })
            .collect();
        // The second record is on line 4 at byte 15.
        assert_eq!(positions, [(1, 0), (2, 4)]);
    }

    #[test]
    fn errors_name_line_and_column() {
        let err = parse_csv(&file(&["0.0,10,abc,,,,,0.9,,,,,,,0"])).unwrap_err();
        assert_eq!(
            err,
            CsvError::NotANumber {
                line: 3,
                column: "gw_y0_mm",
                value: "abc".into()
            }
        );
        assert!(err.to_string().contains("line 3, column gw_y0_mm"));
        let err = parse_csv(&file(&["0.0,10,20,,,12,22,0.9,,,,,,,0"])).unwrap_err();
        assert!(matches!(
            err,
            CsvError::PointAfterGap {
                line: 3,
                column: "gw_x2_mm"
            }
        ));
        let err = parse_csv(&file(&["0.0,10,,,,,,0.9,,,,,,,0"])).unwrap_err();
        assert!(matches!(
            err,
            CsvError::HalfPoint {
                line: 3,
                column: "gw_x0_mm"
            }
        ));
        let err = parse_csv(&file(&["0.0,10,20,0.9"])).unwrap_err();
        assert_eq!(err, CsvError::ColumnCount { line: 3, found: 4 });
        let err = parse_csv(&file(&[
            "0.5,10,20,,,,,0.9,,,,,,,0",
            "0.4,10,20,,,,,0.9,,,,,,,0",
        ]))
        .unwrap_err();
        assert!(matches!(err, CsvError::TimeBackwards { line: 4, .. }));
        let err = parse_csv("t,x\n1,2\n").unwrap_err();
        assert!(matches!(err, CsvError::BadHeader { line: 1, .. }));
        assert_eq!(parse_csv(&file(&[])).unwrap_err(), CsvError::Empty);
        // Lines count comments and blank lines (the csv reader's own positions would not).
        let text = file(&[
            "0.0,10,20,,,,,0.9,,,,,,,0",
            "# pause",
            "",
            "0.1,10,20,,,,,x,,,,,,,0",
        ]);
        assert_eq!(
            parse_csv(&text).unwrap_err(),
            CsvError::NotANumber {
                line: 6,
                column: "gw_confidence",
                value: "x".into()
            }
        );
        let err = parse_csv(&file(&["0.0,10,20,,,,,0.9\r0.1,,,,,,,0"])).unwrap_err();
        assert!(
            matches!(err, CsvError::Malformed { line: 3, .. }),
            "{err:?}"
        );
        let err = parse_csv(&file(&["0.0,NaN,20,,,,,0.9,,,,,,,0"])).unwrap_err();
        assert!(matches!(
            err,
            CsvError::NotANumber {
                column: "gw_x0_mm",
                ..
            }
        ));
    }
}
