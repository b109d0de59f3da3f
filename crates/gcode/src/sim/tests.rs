//! The board's line checking, timing and emergency parser, byte for byte.

use super::*;
use crate::model::RobotModel;
use crate::protocol::frame_numbered;

fn sim() -> SimMarlin {
    let mut s = SimMarlin::new(SimConfig::from_model(&RobotModel::study_robot()));
    s.take_output();
    s
}

fn roundtrip(s: &mut SimMarlin, bytes: &str) -> String {
    s.receive(bytes.as_bytes());
    s.advance(s.now() + 0.001);
    String::from_utf8(s.take_output()).unwrap()
}

#[test]
fn accepts_numbered_lines_and_rejects_gaps() {
    let mut s = sim();
    assert_eq!(roundtrip(&mut s, &frame_numbered(1, "G91")), "ok\n");
    let out = roundtrip(&mut s, &frame_numbered(3, "G91"));
    assert_eq!(
        out,
        "Error:Line Number is not Last Line Number+1, Last Line: 1\nResend: 2\nok\n"
    );
    let bad = frame_numbered(2, "G91").replace("G91", "G90");
    let out = roundtrip(&mut s, &bad);
    assert!(out.starts_with("Error:checksum mismatch"), "{out}");
}

/// Found by the fuzz harness (`firmware_host_lines`): a numbered line with a non-ASCII byte
/// panicked on a string slice inside a multi-byte character.
#[test]
fn non_ascii_bytes_in_host_lines_are_a_checksum_error_not_a_panic() {
    let mut s = sim();
    s.receive(b"N1\xbbJgg\x8eg\xe9 M11M110 4+125\n");
    s.advance(s.now() + 0.001);
    let out = String::from_utf8(s.take_output()).unwrap();
    assert!(out.starts_with("Error:checksum mismatch"), "{out}");
    assert!(out.contains("Resend: 1"), "{out}");
    // Unnumbered garbage is no command; the board still answers the next good line.
    s.receive(b"\xff\xfeG9\xe9\n");
    assert_eq!(
        roundtrip(&mut s, &frame_numbered(1, "G91")).lines().last(),
        Some("ok")
    );
    assert!(s.log().executed.iter().all(|e| e.text.is_ascii()));
}

/// Found by the fuzz harness: `M110 N1e308` set the last line to i64::MAX, and the next
/// line's error overflowed computing the line to resend.
#[test]
fn m110_with_a_huge_number_does_not_overflow_the_next_resend() {
    let mut s = sim();
    assert_eq!(roundtrip(&mut s, &frame_numbered(0, "M110 N1e308")), "ok\n");
    let out = roundtrip(&mut s, &frame_numbered(5, "G91"));
    assert!(out.contains(&format!("Resend: {}", i64::MAX)), "{out}");
    assert_eq!(roundtrip(&mut s, &frame_numbered(0, "M110 N0")), "ok\n");
    assert_eq!(roundtrip(&mut s, &frame_numbered(1, "G91")), "ok\n");
}

#[test]
fn m110_resets_numbering() {
    let mut s = sim();
    roundtrip(&mut s, &frame_numbered(1, "G91"));
    assert_eq!(roundtrip(&mut s, &frame_numbered(0, "M110 N0")), "ok\n");
    assert_eq!(roundtrip(&mut s, &frame_numbered(1, "G90")), "ok\n");
}

#[test]
fn move_duration_follows_feedrate() {
    let mut s = sim();
    roundtrip(&mut s, &frame_numbered(1, "G91"));
    // 10 mm at 10 mm/s with 2000 mm/s² -> 1 s + 10/2000 s.
    roundtrip(&mut s, &frame_numbered(2, "G1 X10 F600"));
    let b = &s.log().blocks[0];
    assert!((b.duration_s - (1.0 + 10.0 / 2000.0)).abs() < 1e-9, "{b:?}");
    s.advance(5.0);
    let out = roundtrip(&mut s, &frame_numbered(3, "M114"));
    assert!(
        out.starts_with("X:10.00 Y:0.00 Z:0.00 A:0.00 B:0.00 Count X:16000"),
        "{out}"
    );
}

#[test]
fn soft_endstops_clamp_and_are_counted() {
    let mut s = sim();
    roundtrip(&mut s, &frame_numbered(1, "G91"));
    roundtrip(&mut s, &frame_numbered(2, "G1 X-5 F600"));
    assert_eq!(s.log().soft_endstop_clamps, 1);
    assert!(s.log().blocks.is_empty());
}

#[test]
fn quick_stop_bypasses_the_queue() {
    let mut s = sim();
    roundtrip(&mut s, &frame_numbered(1, "G91"));
    roundtrip(&mut s, &frame_numbered(2, "G1 X100 F600"));
    s.advance(1.0);
    s.receive(b"M410\n");
    assert_eq!(s.log().quick_stops, 1);
    let steps = s.stepper_steps()[0];
    assert!(steps > 0 && steps < 160_000, "{steps}");
    assert!(s.steppers_enabled());
}

/// Marlin's parser reads words, not whitespace-separated tokens: compact lines and a blank
/// between a letter and its value move the same as the host's spaced form.
#[test]
fn compact_and_spaced_words_move_alike() {
    let mut s = sim();
    roundtrip(&mut s, &frame_numbered(1, "G91"));
    assert_eq!(roundtrip(&mut s, &frame_numbered(2, "G1X10F600")), "ok\n");
    assert_eq!(
        roundtrip(&mut s, &frame_numbered(3, "g1 y 5 f 600")),
        "ok\n"
    );
    let b = &s.log().blocks;
    assert_eq!(b.len(), 2);
    assert_eq!((b[0].to_steps[0], b[1].to_steps[1]), (16_000, 8_000));
    assert_eq!(s.log().executed[1].text, "G1X10F600", "logged as received");
}
