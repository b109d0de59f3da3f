//! Recorded tip tracks as CSV, for `hmmarl tracker replay` (format specified in the README).
//!
//! Parsing takes text, not a path, so it is testable without files; errors name the line (1-based)
//! and column.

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
}

fn column_names() -> Vec<&'static str> {
    HEADER.split(',').collect()
}

fn parse_number(line: usize, column: &'static str, cell: &str) -> Result<f64, CsvError> {
    match cell.trim().parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(CsvError::NotANumber {
            line,
            column,
            value: cell.to_owned(),
        }),
    }
}

fn parse_device(
    line: usize,
    names: &[&'static str],
    cells: &[&str],
) -> Result<DevicePoints, CsvError> {
    let mut points = Vec::with_capacity(POINTS_PER_DEVICE);
    let mut gap = false;
    for i in 0..POINTS_PER_DEVICE {
        let (x, y) = (cells[2 * i].trim(), cells[2 * i + 1].trim());
        match (x.is_empty(), y.is_empty()) {
            (true, true) => gap = true,
            (false, false) => {
                if gap {
                    return Err(CsvError::PointAfterGap {
                        line,
                        column: names[2 * i],
                    });
                }
                let x = parse_number(line, names[2 * i], x)? as f32;
                let y = parse_number(line, names[2 * i + 1], y)? as f32;
                points.push([x, y]);
            }
            _ => {
                return Err(CsvError::HalfPoint {
                    line,
                    column: names[2 * i],
                });
            }
        }
    }
    let confidence = parse_number(line, names[6], cells[6])? as f32;
    Ok(DevicePoints::new(&points, confidence).expect("at most POINTS_PER_DEVICE points"))
}

/// Parses a replay file. Rows are checked for shape only; the values (image bounds, confidence
/// range) are checked by the receiver like any other sample.
pub fn parse_csv(text: &str) -> Result<Vec<ReplayRow>, CsvError> {
    let names = column_names();
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim_start().starts_with('#') && !l.trim().is_empty());
    match lines.next() {
        Some((_, l)) if l.trim() == HEADER => {}
        Some((line, l)) => {
            return Err(CsvError::BadHeader {
                line,
                found: l.to_owned(),
            });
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
        let cells: Vec<&str> = l.split(',').collect();
        if cells.len() != COLUMNS {
            return Err(CsvError::ColumnCount {
                line,
                found: cells.len(),
            });
        }
        let t_s = parse_number(line, names[0], cells[0])?;
        if t_s < 0.0 || t_s < previous {
            return Err(CsvError::TimeBackwards {
                line,
                t_s,
                previous,
            });
        }
        previous = t_s;
        let guidewire = parse_device(line, &names[1..8], &cells[1..8])?;
        let catheter = parse_device(line, &names[8..15], &cells[8..15])?;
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
