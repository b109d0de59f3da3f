//! The firmware's reading of a host line, after Marlin 2.1: `queue.cpp` splits off the line
//! number and the checksum, `parser.cpp` cuts the command into words (a letter and a number).
//!
//! Pure functions on text; the board decides what an error is ([`super::SimMarlin`] checks the
//! line number against the last one and the checksum against the bytes).

/// A host line without its line end, split as Marlin's serial reader sees it.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Line<'a> {
    /// `N<n>` at the start.
    pub number: Option<LineNumber>,
    /// `*<checksum>` (the last `*` of the line).
    pub checksum: Option<Checksum>,
    /// The command: after the line number, before the checksum, trimmed.
    pub command: &'a str,
}

/// The number Marlin checks against its last line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct LineNumber {
    /// The value; for a line containing `M110` the number of the first `N` from the fifth byte
    /// on (M110's argument, as Marlin's `strchr(command + 4, 'N')` finds it).
    pub value: i64,
    /// The line holds `M110`: Marlin accepts it whatever the last line was.
    pub m110: bool,
}

/// The checksum field and the checksum of the bytes before it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Checksum {
    /// XOR of every byte before the `*`.
    pub computed: u8,
    /// The number after the `*` (`None`: not a number).
    pub written: Option<i64>,
}

impl Checksum {
    /// Whether the line arrived as the host framed it.
    pub fn matches(&self) -> bool {
        self.written == Some(i64::from(self.computed))
    }
}

/// Splits a line; `None` when nothing but blanks and a comment (`;` to the end) is left.
///
/// Marlin drops a comment while it reads, so a `*checksum` after a `;` is not seen. Byte
/// offsets are only taken at ASCII bytes, so any text is safe to split.
pub(super) fn split_line(raw: &str) -> Option<Line<'_>> {
    let text = raw.split(';').next().unwrap_or("").trim();
    if text.is_empty() {
        return None;
    }
    let bytes = text.as_bytes();
    let star = text.rfind('*');
    let checksum = star.map(|i| Checksum {
        computed: crate::protocol::checksum(&bytes[..i]),
        written: text[i + 1..].trim().parse().ok(),
    });
    let body_end = star.unwrap_or(text.len());
    if bytes[0] != b'N' {
        return Some(Line {
            number: None,
            checksum,
            command: text[..body_end].trim(),
        });
    }
    let m110 = text.contains("M110");
    let npos = if m110 {
        bytes
            .iter()
            .skip(4)
            .position(|&b| b == b'N')
            .map_or(0, |i| i + 4)
    } else {
        0
    };
    let number = LineNumber {
        value: leading_integer(&text[npos + 1..]),
        m110,
    };
    // The command starts after the N word and the blanks behind it.
    let after_n = 1 + text[1..]
        .bytes()
        .position(|b| !(b.is_ascii_digit() || b == b'-' || b == b'+'))
        .unwrap_or(text.len() - 1);
    let command = text
        .get(after_n..body_end.max(after_n))
        .unwrap_or("")
        .trim();
    Some(Line {
        number: Some(number),
        checksum,
        command,
    })
}

/// `strtol` without the leading blanks: an optional sign and the digits after it, saturating;
/// 0 when there are no digits.
fn leading_integer(s: &str) -> i64 {
    let b = s.as_bytes();
    let (negative, digits_from) = match b.first() {
        Some(b'-') => (true, 1),
        Some(b'+') => (false, 1),
        _ => (false, 0),
    };
    let mut value: i64 = 0;
    for &d in b[digits_from..].iter().take_while(|d| d.is_ascii_digit()) {
        let d = i64::from(d - b'0');
        value = value
            .saturating_mul(10)
            .saturating_add(if negative { -d } else { d });
    }
    value
}

/// The code of a command: `G1`, `M110`, ... (`G01` is `G1`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Code {
    /// The letter, upper case.
    pub letter: char,
    /// The number after it.
    pub number: u32,
    /// Marlin's subcode (`G92.1` has 1); no handler of the simulation takes one.
    pub subcode: Option<u32>,
}

/// A parameter word: a letter and its value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Word {
    /// The letter, upper case.
    pub letter: char,
    /// The number after it (blanks between allowed, as in Marlin); `None` when there is none.
    pub value: Option<f64>,
}

/// A command cut into words.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct Command {
    /// The command as received (without line number, checksum and comment), for the log.
    pub text: String,
    /// `None` when the command does not start with a letter and a number.
    pub code: Option<Code>,
    /// The parameters in order.
    pub words: Vec<Word>,
}

impl Command {
    /// Parses a command (the `command` of a [`Line`]).
    pub fn parse(text: &str) -> Command {
        let b = text.as_bytes();
        let mut i = skip_blanks(b, 0);
        let mut code = None;
        if i < b.len() && b[i].is_ascii_alphabetic() {
            let digits = count_digits(b, i + 1);
            if digits > 0 {
                let letter = char::from(b[i].to_ascii_uppercase());
                let number = parse_digits(&b[i + 1..i + 1 + digits]);
                i += 1 + digits;
                let mut subcode = None;
                if b.get(i) == Some(&b'.') && count_digits(b, i + 1) > 0 {
                    let n = count_digits(b, i + 1);
                    subcode = Some(parse_digits(&b[i + 1..i + 1 + n]));
                    i += 1 + n;
                }
                code = Some(Code {
                    letter,
                    number,
                    subcode,
                });
            }
        }
        let mut words = Vec::new();
        if code.is_some() {
            // Marlin's `parser.cpp`: a letter, blanks, the value; then skip the value's
            // characters (digits, `.`, signs) and blanks. Anything else is skipped.
            while i < b.len() {
                let c = b[i];
                i += 1;
                if !c.is_ascii_alphabetic() {
                    continue;
                }
                i = skip_blanks(b, i);
                let (value, len) = float_prefix(&text[i..]);
                words.push(Word {
                    letter: char::from(c.to_ascii_uppercase()),
                    value,
                });
                if len > 0 {
                    i += len;
                }
                while i < b.len() && (b[i].is_ascii_digit() || matches!(b[i], b'.' | b'-' | b'+')) {
                    i += 1;
                }
            }
        }
        Command {
            text: text.to_string(),
            code,
            words,
        }
    }

    /// `(letter, number)` of a code without subcode, for matching handlers.
    pub fn name(&self) -> Option<(char, u32)> {
        self.code
            .filter(|c| c.subcode.is_none())
            .map(|c| (c.letter, c.number))
    }

    /// The value of parameter `letter`; the last one counts when it is repeated (Marlin's
    /// FASTER_GCODE_PARSER, on by default).
    pub fn value(&self, letter: char) -> Option<f64> {
        self.words
            .iter()
            .rev()
            .find(|w| w.letter == letter)
            .and_then(|w| w.value)
    }

    /// Whether parameter `letter` appears, with or without a value.
    pub fn has(&self, letter: char) -> bool {
        self.words.iter().any(|w| w.letter == letter)
    }
}

fn skip_blanks(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && b[i] == b' ' {
        i += 1;
    }
    i
}

fn count_digits(b: &[u8], from: usize) -> usize {
    b.get(from..)
        .map_or(0, |s| s.iter().take_while(|d| d.is_ascii_digit()).count())
}

fn parse_digits(digits: &[u8]) -> u32 {
    digits.iter().fold(0u32, |v, d| {
        v.saturating_mul(10).saturating_add(u32::from(d - b'0'))
    })
}

/// The longest prefix of `s` that is a decimal number (`strtod`'s syntax without hexadecimal,
/// infinities and NaN): its value and length; `(None, 0)` when there is none.
fn float_prefix(s: &str) -> (Option<f64>, usize) {
    let b = s.as_bytes();
    let mut i = usize::from(matches!(b.first(), Some(b'+' | b'-')));
    let int_digits = count_digits(b, i);
    i += int_digits;
    let mut frac_digits = 0;
    if b.get(i) == Some(&b'.') {
        frac_digits = count_digits(b, i + 1);
        if int_digits + frac_digits > 0 {
            i += 1 + frac_digits;
        }
    }
    if int_digits + frac_digits == 0 {
        return (None, 0);
    }
    if matches!(b.get(i), Some(b'e' | b'E')) {
        let sign = usize::from(matches!(b.get(i + 1), Some(b'+' | b'-')));
        let exp_digits = count_digits(b, i + 1 + sign);
        if exp_digits > 0 {
            i += 1 + sign + exp_digits;
        }
    }
    (s[..i].parse().ok(), i)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_numbered_line_splits_into_number_command_and_checksum() {
        // XOR of the bytes of "N12 G1 X1": 78 ^ 49 ^ 50 ^ 32 ^ 71 ^ 49 ^ 32 ^ 88 ^ 49 = 82.
        let l = split_line("N12 G1 X1*82 ; move").unwrap();
        assert_eq!(
            l.number,
            Some(LineNumber {
                value: 12,
                m110: false
            })
        );
        assert_eq!(l.command, "G1 X1");
        assert_eq!(
            l.checksum,
            Some(Checksum {
                computed: 82,
                written: Some(82)
            })
        );
        assert!(l.checksum.unwrap().matches());
        // M110 takes its number from its argument, as Marlin does.
        let l = split_line("N7 M110 N42*0").unwrap();
        assert_eq!(
            l.number,
            Some(LineNumber {
                value: 42,
                m110: true
            })
        );
        assert!(!l.checksum.unwrap().matches());
        // A comment hides the checksum behind it; blank lines are nothing.
        assert_eq!(split_line("N3 G91 ; *5").unwrap().checksum, None);
        assert_eq!(split_line("   ; only a comment"), None);
        assert_eq!(split_line("M410").unwrap().command, "M410");
    }

    #[test]
    fn words_are_letters_with_numbers_spaces_or_not() {
        let c = Command::parse("g1X10.5 y-2 F 600 A+.25 B1e2");
        assert_eq!(c.name(), Some(('G', 1)));
        assert_eq!(c.value('X'), Some(10.5));
        assert_eq!(c.value('Y'), Some(-2.0));
        assert_eq!(c.value('F'), Some(600.0));
        assert_eq!(c.value('A'), Some(0.25));
        assert_eq!(c.value('B'), Some(100.0));
        assert_eq!(Command::parse("G01 X1").name(), Some(('G', 1)));
        let home = Command::parse("G28 X");
        assert!(home.has('X') && home.value('X').is_none() && !home.has('Y'));
        assert_eq!(Command::parse("M110 N0").value('N'), Some(0.0));
        assert_eq!(Command::parse("G92.1").name(), None);
        assert_eq!(Command::parse("??G9?").code, None);
        assert_eq!(Command::parse("").code, None);
        assert_eq!(Command::parse("G1 X1 X2").value('X'), Some(2.0));
    }

    #[test]
    fn odd_text_never_panics() {
        for s in [
            "N",
            "N-",
            "N*",
            "*",
            "N1\u{bb}Jgg M110 4+125",
            "M110\u{e9}N",
            "G1 X-",
            "G1 X.",
        ] {
            if let Some(l) = split_line(s) {
                Command::parse(l.command);
            }
        }
        assert_eq!(leading_integer("99999999999999999999999"), i64::MAX);
        assert_eq!(leading_integer("-7x"), -7);
        assert_eq!(leading_integer("x"), 0);
    }
}
