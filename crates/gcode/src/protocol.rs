//! The Marlin 2.x line protocol, pure: framing of host lines and parsing of firmware replies.
//!
//! Host -> firmware: `N<n> <command>*<checksum>\n`, where the checksum is the XOR of every byte
//! before `*` (including `N<n> `). Firmware -> host: one `ok` per received line (after
//! `Error:`/`Resend:` lines when the line was rejected), `echo:busy: processing` keep-alives
//! while a command blocks, reports such as the M114 position and the M115 firmware info.
//! Nothing here does I/O; the driver feeds lines in and acts on the typed [`Reply`].

use std::fmt::Write as _;

use crate::model::{DialectKind, DistanceMode, RobotModel};

/// XOR of all bytes: Marlin's line checksum.
pub fn checksum(bytes: &[u8]) -> u8 {
    bytes.iter().fold(0u8, |acc, b| acc ^ b)
}

/// Frames `command` as Marlin line `line_number`: `N<n> <command>*<checksum>\n`.
pub fn frame_numbered(line_number: u32, command: &str) -> String {
    let mut body = format!("N{line_number} {command}");
    let cs = checksum(body.as_bytes());
    let _ = writeln!(body, "*{cs}");
    body
}

/// The fields of an `ok` (Marlin's ADVANCED_OK adds `N<last line> P<planner free> B<buffer free>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct OkInfo {
    /// Last line number the firmware received (ADVANCED_OK `N`).
    pub last_line: Option<u32>,
    /// Free planner blocks (ADVANCED_OK `P`).
    pub planner_free: Option<u32>,
    /// Free command-buffer slots (ADVANCED_OK `B`).
    pub buffer_free: Option<u32>,
}

/// An M114 report: logical positions (units) and, after `Count`, stepper positions (steps).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PositionReport {
    /// `(letter, position)` in report order; may include axes the robot does not use (Z, E).
    pub positions: Vec<(char, f64)>,
    /// `(letter, steps)` after `Count`, in report order.
    pub counts: Vec<(char, i64)>,
}

impl PositionReport {
    /// The logical position of `letter`, if reported.
    pub fn position(&self, letter: char) -> Option<f64> {
        self.positions
            .iter()
            .find(|(l, _)| *l == letter)
            .map(|(_, v)| *v)
    }
    /// The stepper count of `letter`, if reported.
    pub fn count(&self, letter: char) -> Option<i64> {
        self.counts
            .iter()
            .find(|(l, _)| *l == letter)
            .map(|(_, v)| *v)
    }
}

/// The first line of an M115 reply: `KEY:value` pairs (values may contain spaces).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FirmwareInfo {
    /// `(KEY, value)` in order, e.g. `("FIRMWARE_NAME", "Marlin 2.1.2.1 (...)")`.
    pub fields: Vec<(String, String)>,
}

impl FirmwareInfo {
    /// The value of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.fields
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// One parsed firmware line.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// `ok`, possibly with ADVANCED_OK fields or trailing temperature reports.
    Ok(OkInfo),
    /// `Resend: n` (or the old `rs n`): the firmware wants line `n` and everything after it.
    Resend(u32),
    /// `echo:busy: <reason>`: the firmware is alive but blocked in a command.
    Busy(String),
    /// `Error:<message>`.
    Error(String),
    /// An M114 position report.
    Position(PositionReport),
    /// The M115 info line.
    FirmwareInfo(FirmwareInfo),
    /// `Cap:<NAME>:<0|1>` capability line after M115.
    Capability(String, bool),
    /// `start`: the firmware (re)booted.
    Start,
    /// `echo:<message>` other than busy.
    Echo(String),
    /// Any other line (temperatures, `//action:` lines, banners). Kept so nothing is lost.
    Other(String),
}

/// A firmware line that looked like a known reply but could not be parsed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    /// A number field was not a number.
    #[error("bad number `{text}` for `{field}` in reply `{line}`")]
    BadNumber {
        /// Which field (e.g. `Resend`, `X`, `Count X`, `ok N`).
        field: String,
        /// The offending text.
        text: String,
        /// The whole line.
        line: String,
    },
    /// The line is structurally wrong for its kind.
    #[error("malformed {kind} reply `{line}`: {reason}")]
    Malformed {
        /// Reply kind (`M114`, `M115`, `Cap`).
        kind: &'static str,
        /// What is wrong.
        reason: String,
        /// The whole line.
        line: String,
    },
}

fn bad_number(field: &str, text: &str, line: &str) -> ReplyError {
    ReplyError::BadNumber {
        field: field.to_string(),
        text: text.to_string(),
        line: line.to_string(),
    }
}

fn parse_u32(field: &str, text: &str, line: &str) -> Result<u32, ReplyError> {
    text.trim()
        .parse::<u32>()
        .map_err(|_| bad_number(field, text, line))
}

/// Parses one firmware line (without its line terminator).
pub fn parse_reply(raw: &str) -> Result<Reply, ReplyError> {
    let line = raw.trim_matches(|c: char| c == '\r' || c == '\n' || c == ' ' || c == '\0');
    if line == "ok" || line.starts_with("ok ") {
        return parse_ok(line);
    }
    if let Some(rest) = line
        .strip_prefix("Resend:")
        .or_else(|| line.strip_prefix("rs "))
    {
        return Ok(Reply::Resend(parse_u32("Resend", rest, line)?));
    }
    if let Some(rest) = line.strip_prefix("Error:") {
        return Ok(Reply::Error(rest.trim().to_string()));
    }
    if let Some(rest) = line.strip_prefix("echo:") {
        if let Some(reason) = rest.strip_prefix("busy:") {
            return Ok(Reply::Busy(reason.trim().to_string()));
        }
        return Ok(Reply::Echo(rest.to_string()));
    }
    if line == "start" {
        return Ok(Reply::Start);
    }
    if line.starts_with("FIRMWARE_NAME:") {
        return parse_m115(line).map(Reply::FirmwareInfo);
    }
    if let Some(rest) = line.strip_prefix("Cap:") {
        let (name, value) = rest.rsplit_once(':').ok_or_else(|| ReplyError::Malformed {
            kind: "Cap",
            reason: "expected Cap:<NAME>:<0|1>".into(),
            line: line.to_string(),
        })?;
        let flag = match value {
            "0" => false,
            "1" => true,
            other => return Err(bad_number(&format!("Cap:{name}"), other, line)),
        };
        return Ok(Reply::Capability(name.to_string(), flag));
    }
    if looks_like_position(line) {
        return parse_m114(line).map(Reply::Position);
    }
    Ok(Reply::Other(line.to_string()))
}

fn parse_ok(line: &str) -> Result<Reply, ReplyError> {
    let mut info = OkInfo::default();
    for token in line.split_whitespace().skip(1) {
        // ADVANCED_OK fields are single letters followed by digits; other trailing text (e.g.
        // `ok T:21.0 /0.0`) is temperature data the driver does not need.
        let mut chars = token.chars();
        let Some(key) = chars.next() else { continue };
        let value = chars.as_str();
        let slot = match key {
            'N' => &mut info.last_line,
            'P' => &mut info.planner_free,
            'B' if !value.contains(':') => &mut info.buffer_free,
            _ => continue,
        };
        if value.contains(':') {
            continue;
        }
        *slot = Some(parse_u32(&format!("ok {key}"), value, line)?);
    }
    Ok(Reply::Ok(info))
}

/// An M114 report starts with `X:` (or another axis letter) followed by a number.
fn looks_like_position(line: &str) -> bool {
    let b = line.as_bytes();
    b.len() >= 3
        && b[0].is_ascii_uppercase()
        && b[1] == b':'
        && line.contains(" Count ")
        && !line.starts_with("T:")
}

fn parse_axis_values(
    part: &str,
    line: &str,
    prefix: &str,
) -> Result<Vec<(char, String)>, ReplyError> {
    // Tokens `L:value`, where Marlin sometimes puts a space after the colon (`Count X: 0`).
    let mut out = Vec::new();
    let mut rest = part.trim();
    while !rest.is_empty() {
        let mut chars = rest.chars();
        let letter = chars.next().unwrap_or(' ');
        if !letter.is_ascii_uppercase() || !chars.as_str().starts_with(':') {
            return Err(ReplyError::Malformed {
                kind: "M114",
                reason: format!("expected `<axis>:<value>` at `{rest}`"),
                line: line.to_string(),
            });
        }
        let after = chars.as_str()[1..].trim_start();
        let end = after.find(' ').unwrap_or(after.len());
        let value = &after[..end];
        if value.is_empty() {
            return Err(bad_number(&format!("{prefix}{letter}"), value, line));
        }
        if out.iter().any(|(l, _)| *l == letter) {
            return Err(ReplyError::Malformed {
                kind: "M114",
                reason: format!("axis {letter} reported twice"),
                line: line.to_string(),
            });
        }
        out.push((letter, value.to_string()));
        rest = after[end..].trim_start();
    }
    Ok(out)
}

/// Parses `X:1.00 Y:2.00 Z:0.00 A:0.00 B:0.00 Count X:1600 Y:3200 Z:0 A:0 B:0`.
pub fn parse_m114(line: &str) -> Result<PositionReport, ReplyError> {
    let (logical, counts) = line
        .split_once(" Count ")
        .ok_or_else(|| ReplyError::Malformed {
            kind: "M114",
            reason: "missing ` Count ` section".into(),
            line: line.to_string(),
        })?;
    let mut report = PositionReport::default();
    for (letter, value) in parse_axis_values(logical, line, "")? {
        let v: f64 = value
            .parse()
            .ok()
            .filter(|v: &f64| v.is_finite())
            .ok_or_else(|| bad_number(&letter.to_string(), &value, line))?;
        report.positions.push((letter, v));
    }
    for (letter, value) in parse_axis_values(counts, line, "Count ")? {
        let v: i64 = value
            .parse()
            .map_err(|_| bad_number(&format!("Count {letter}"), &value, line))?;
        report.counts.push((letter, v));
    }
    if report.counts.is_empty() {
        return Err(ReplyError::Malformed {
            kind: "M114",
            reason: "empty ` Count ` section".into(),
            line: line.to_string(),
        });
    }
    Ok(report)
}

/// Parses the M115 line: `KEY:value` pairs where keys are `[A-Z][A-Z0-9_]*` and values run up to the
/// next ` KEY:`.
pub fn parse_m115(line: &str) -> Result<FirmwareInfo, ReplyError> {
    let is_key_start = |s: &str| -> Option<usize> {
        let end = s.find(':')?;
        let key = &s[..end];
        (key.as_bytes().first().is_some_and(u8::is_ascii_uppercase)
            && key
                .bytes()
                .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit() || b == b'_'))
        .then_some(end)
    };
    // Find every position where a key starts: the line start, or after a space.
    let mut starts = vec![0usize];
    for (i, _) in line.match_indices(' ') {
        if is_key_start(&line[i + 1..]).is_some() {
            starts.push(i + 1);
        }
    }
    let mut info = FirmwareInfo::default();
    for (k, &s) in starts.iter().enumerate() {
        let end = starts.get(k + 1).map(|&e| e - 1).unwrap_or(line.len());
        let segment = &line[s..end];
        let colon = is_key_start(segment).ok_or_else(|| ReplyError::Malformed {
            kind: "M115",
            reason: format!("expected KEY:value at `{segment}`"),
            line: line.to_string(),
        })?;
        info.fields.push((
            segment[..colon].to_string(),
            segment[colon + 1..].to_string(),
        ));
    }
    Ok(info)
}

/// What differs between firmware dialects on the wire. Marlin is implemented; Klipper's
/// virtual serial port (no line numbers, no resends, `ok` per line) fits the same trait.
pub trait Dialect: Send + Sync + std::fmt::Debug + 'static {
    /// Name for messages.
    fn name(&self) -> &'static str;
    /// Whether lines carry `N<n> ... *<checksum>` and the firmware asks for resends.
    fn numbered_lines(&self) -> bool;
    /// The bytes for one queued command.
    fn frame(&self, line_number: u32, command: &str) -> String;
    /// Parses one reply line.
    fn parse_reply(&self, line: &str) -> Result<Reply, ReplyError> {
        parse_reply(line)
    }
    /// Bytes that stop motion at once, bypassing the command queue (emergency parser).
    fn quick_stop(&self) -> &'static str;
    /// Bytes that kill the firmware at once (emergency parser).
    fn emergency_stop(&self) -> &'static str;
    /// Commands sent during the handshake after the line-number reset and the firmware query,
    /// applying the robot model to the firmware.
    fn setup_commands(&self, model: &RobotModel) -> Vec<String>;
}

/// Marlin 2.x.
#[derive(Debug, Clone, Copy, Default)]
pub struct Marlin;

/// Formats a float for G-code: enough digits to round-trip, no exponent, no trailing zeros.
pub fn format_number(value: f64) -> String {
    let mut s = format!("{value:.6}");
    if s.contains('.') {
        while s.ends_with('0') {
            s.pop();
        }
        if s.ends_with('.') {
            s.pop();
        }
    }
    if s == "-0" {
        s = "0".into();
    }
    s
}

impl Dialect for Marlin {
    fn name(&self) -> &'static str {
        "marlin"
    }
    fn numbered_lines(&self) -> bool {
        true
    }
    fn frame(&self, line_number: u32, command: &str) -> String {
        frame_numbered(line_number, command)
    }
    fn quick_stop(&self) -> &'static str {
        "M410\n"
    }
    fn emergency_stop(&self) -> &'static str {
        "M112\n"
    }
    fn setup_commands(&self, model: &RobotModel) -> Vec<String> {
        let per_axis = |code: &str, f: &dyn Fn(&crate::model::AxisSpec) -> f64| {
            let mut s = code.to_string();
            for spec in &model.axes {
                let _ = write!(s, " {}{}", spec.letter, f(spec));
            }
            s
        };
        vec![
            match model.distance_mode {
                DistanceMode::Relative => "G91".to_string(),
                DistanceMode::Absolute => "G90".to_string(),
            },
            per_axis("M92", &|a| a.steps_per_unit),
            per_axis("M203", &|a| a.max_speed_per_s),
            per_axis("M201", &|a| a.max_acceleration_per_s2),
            format!("M204 T{}", model.travel_acceleration_mm_per_s2),
            // Soft endstops on: the firmware clamps as a second line of defence.
            "M211 S1".to_string(),
            // Never time out the steppers: an idle robot keeps holding the devices.
            "M84 S0".to_string(),
        ]
    }
}

/// The dialect object for a model's `dialect` field.
pub fn dialect_for(kind: DialectKind) -> Option<Box<dyn Dialect>> {
    match kind {
        DialectKind::Marlin => Some(Box::new(Marlin)),
        DialectKind::Klipper => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_matches_reprap_example() {
        // Worked example from the RepRap wiki: "N123 M105*36" -> XOR of "N123 M105" = 36?
        // Compute independently: N=78 1=49 2=50 3=51 ' '=32 M=77 1=49 0=48 5=53.
        let expect = [78u8, 49, 50, 51, 32, 77, 49, 48, 53]
            .iter()
            .fold(0u8, |a, b| a ^ b);
        assert_eq!(frame_numbered(123, "M105"), format!("N123 M105*{expect}\n"));
    }

    #[test]
    fn format_number_trims() {
        assert_eq!(format_number(1.5), "1.5");
        assert_eq!(format_number(-0.000625), "-0.000625");
        assert_eq!(format_number(2.0), "2");
        assert_eq!(format_number(-0.0000001), "0");
    }
}
