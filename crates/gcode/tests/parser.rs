//! Acceptance 4: the reply parser on literal Marlin lines, and malformed input gives typed
//! errors, never panics.

use gcode::protocol::{Reply, ReplyError, checksum, frame_numbered, parse_m114, parse_reply};
use proptest::prelude::*;

#[test]
fn plain_ok() {
    assert_eq!(parse_reply("ok").unwrap(), Reply::Ok(Default::default()));
    assert_eq!(parse_reply("ok\r").unwrap(), Reply::Ok(Default::default()));
}

#[test]
fn advanced_ok() {
    let Reply::Ok(info) = parse_reply("ok N4321 P15 B3").unwrap() else {
        panic!()
    };
    assert_eq!(info.last_line, Some(4321));
    assert_eq!(info.planner_free, Some(15));
    assert_eq!(info.buffer_free, Some(3));
}

#[test]
fn ok_with_temperatures_is_an_ok() {
    let Reply::Ok(info) = parse_reply("ok T:21.48 /0.00 B:21.10 /0.00 @:0 B@:0").unwrap() else {
        panic!()
    };
    assert_eq!(info.last_line, None);
    assert_eq!(info.buffer_free, None);
}

#[test]
fn resend_both_spellings() {
    assert_eq!(parse_reply("Resend: 57").unwrap(), Reply::Resend(57));
    assert_eq!(parse_reply("rs 57").unwrap(), Reply::Resend(57));
    assert!(matches!(
        parse_reply("Resend: x"),
        Err(ReplyError::BadNumber { .. })
    ));
}

#[test]
fn error_lines() {
    assert_eq!(
        parse_reply("Error:checksum mismatch, Last Line: 56").unwrap(),
        Reply::Error("checksum mismatch, Last Line: 56".into())
    );
    assert_eq!(
        parse_reply("Error:Line Number is not Last Line Number+1, Last Line: 12").unwrap(),
        Reply::Error("Line Number is not Last Line Number+1, Last Line: 12".into())
    );
    assert_eq!(
        parse_reply("Error:Printer halted. kill() called!").unwrap(),
        Reply::Error("Printer halted. kill() called!".into())
    );
}

#[test]
fn busy_and_echo() {
    assert_eq!(
        parse_reply("echo:busy: processing").unwrap(),
        Reply::Busy("processing".into())
    );
    assert_eq!(
        parse_reply("echo:busy: paused for user").unwrap(),
        Reply::Busy("paused for user".into())
    );
    assert_eq!(
        parse_reply("echo:Unknown command: \"G99\"").unwrap(),
        Reply::Echo("Unknown command: \"G99\"".into())
    );
    assert_eq!(parse_reply("start").unwrap(), Reply::Start);
}

#[test]
fn m114_classic() {
    let Reply::Position(p) =
        parse_reply("X:10.00 Y:0.00 Z:0.00 E:0.00 Count X:800 Y:0 Z:0").unwrap()
    else {
        panic!()
    };
    assert_eq!(p.position('X'), Some(10.0));
    assert_eq!(p.position('E'), Some(0.0));
    assert_eq!(p.count('X'), Some(800));
    assert_eq!(p.count('A'), None);
}

#[test]
fn m114_with_extra_axes_and_spaced_counts() {
    let line =
        "X:300.00 Y:350.00 Z:0.00 A:-12.34 B:720.00 Count X: 480000 Y:560000 Z:0 A:-110 B:6400";
    let p = parse_m114(line).unwrap();
    assert_eq!(
        p.positions,
        vec![
            ('X', 300.0),
            ('Y', 350.0),
            ('Z', 0.0),
            ('A', -12.34),
            ('B', 720.0)
        ]
    );
    assert_eq!(
        p.counts,
        vec![
            ('X', 480000),
            ('Y', 560000),
            ('Z', 0),
            ('A', -110),
            ('B', 6400)
        ]
    );
}

#[test]
fn m114_malformed_is_typed() {
    assert!(matches!(
        parse_reply("X:1.00 Y:zz Count X:1 Y:2"),
        Err(ReplyError::BadNumber { field, .. }) if field == "Y"
    ));
    assert!(matches!(
        parse_reply("X:1.00 Y:2.00 Count X:1.5 Y:2"),
        Err(ReplyError::BadNumber { field, .. }) if field == "Count X"
    ));
    assert!(matches!(
        parse_reply("X:1.00 X:2.00 Count X:1"),
        Err(ReplyError::Malformed { .. })
    ));
}

#[test]
fn m115_info_and_capabilities() {
    let line = "FIRMWARE_NAME:Marlin 2.1.2.1 (Jun 17 2023 12:00:00) SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 MACHINE_TYPE:Octopus V1.1 EXTRUDER_COUNT:0 AXIS_COUNT:5 UUID:cede2a2f-41a2-4748-9b12-c55c62f367ff";
    let Reply::FirmwareInfo(info) = parse_reply(line).unwrap() else {
        panic!()
    };
    assert_eq!(
        info.get("FIRMWARE_NAME"),
        Some("Marlin 2.1.2.1 (Jun 17 2023 12:00:00)")
    );
    assert_eq!(info.get("MACHINE_TYPE"), Some("Octopus V1.1"));
    assert_eq!(info.get("AXIS_COUNT"), Some("5"));
    assert_eq!(info.fields.len(), 7);
    assert_eq!(
        parse_reply("Cap:EMERGENCY_PARSER:1").unwrap(),
        Reply::Capability("EMERGENCY_PARSER".into(), true)
    );
    assert!(parse_reply("Cap:EEPROM:2").is_err());
}

#[test]
fn other_lines_are_kept() {
    assert_eq!(
        parse_reply("//action:notification Ready").unwrap(),
        Reply::Other("//action:notification Ready".into())
    );
}

#[test]
fn checksum_is_xor_of_everything_before_the_star() {
    let f = frame_numbered(7, "G1 X1.5 F600");
    let (body, cs) = f.trim_end().split_once('*').unwrap();
    assert_eq!(cs.parse::<u8>().unwrap(), checksum(body.as_bytes()));
    assert!(body.starts_with("N7 "));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..120)) {
        let line = String::from_utf8_lossy(&bytes);
        let _ = parse_reply(&line);
    }

    #[test]
    fn mutated_replies_never_panic(
        which in 0usize..6,
        pos in 0usize..100,
        byte in any::<u8>(),
    ) {
        let samples = [
            "ok N4321 P15 B3",
            "Resend: 57",
            "X:300.00 Y:350.00 Z:0.00 A:-12.34 B:720.00 Count X: 480000 Y:560000 Z:0 A:-110 B:6400",
            "FIRMWARE_NAME:Marlin 2.1.2.1 (x) PROTOCOL_VERSION:1.0 AXIS_COUNT:5",
            "Cap:EMERGENCY_PARSER:1",
            "echo:busy: processing",
        ];
        let mut b = samples[which].as_bytes().to_vec();
        let i = pos % b.len();
        b[i] = byte;
        let line = String::from_utf8_lossy(&b);
        match parse_reply(&line) {
            Ok(_) => {}
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }

    #[test]
    fn m114_reports_round_trip(
        xs in proptest::collection::vec((-1.0e4f64..1.0e4, -10_000_000i64..10_000_000), 1..9)
    ) {
        let letters = ['X', 'Y', 'Z', 'A', 'B', 'C', 'U', 'V', 'W'];
        let mut line = String::new();
        for (k, (p, _)) in xs.iter().enumerate() {
            line.push_str(&format!("{}:{p:.2} ", letters[k]));
        }
        line.push_str("Count");
        for (k, (_, c)) in xs.iter().enumerate() {
            line.push_str(&format!(" {}:{c}", letters[k]));
        }
        let r = parse_m114(&line).unwrap();
        for (k, (p, c)) in xs.iter().enumerate() {
            prop_assert!((r.position(letters[k]).unwrap() - p).abs() <= 0.005 + 1e-9);
            prop_assert_eq!(r.count(letters[k]), Some(*c));
        }
    }
}
