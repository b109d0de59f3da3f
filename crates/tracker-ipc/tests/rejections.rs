//! Every way a wire message can be malformed is rejected with a reason naming the field.

mod common;

use common::tip;
use tracker_ipc::messages::{ControllerStatus, OperatorCommand, TipSample};
use tracker_ipc::values::{
    decode_operator, decode_status, decode_tip, encode_operator, encode_status, encode_tip,
};
use tracker_ipc::{
    ActiveAgent, CommandKind, ControllerMode, Device, Field, Operator, Rejection, Status,
};

fn good() -> TipSample {
    encode_tip(&tip(7, 1_700_000_000_000_000_000))
}

fn rejected(sample: TipSample) -> Rejection {
    decode_tip(&sample).expect_err("must be rejected")
}

#[test]
fn a_good_sample_decodes_to_the_same_values() {
    let t = tip(7, 1_700_000_000_000_000_000);
    assert_eq!(decode_tip(&encode_tip(&t)).unwrap(), t);
}

#[test]
fn nan_point_is_rejected() {
    let mut s = good();
    s.catheter.points_mm[1][1] = f32::NAN;
    let r = rejected(s);
    assert!(
        matches!(r, Rejection::NonFinite { field: Field::Point { device: Device::Catheter, index: 1 }, value } if value.is_nan()),
        "{r:?}"
    );
    assert_eq!(r.to_string(), "catheter.points_mm[1] is not finite (NaN)");
}

#[test]
fn infinite_point_is_rejected() {
    let mut s = good();
    s.guidewire.points_mm[0][0] = f32::INFINITY;
    assert!(matches!(
        rejected(s),
        Rejection::NonFinite {
            field: Field::Point {
                device: Device::Guidewire,
                index: 0
            },
            ..
        }
    ));
}

#[test]
fn nan_in_an_invalid_point_is_ignored() {
    let mut s = good();
    s.catheter.points_mm[2] = [f32::NAN, f32::NAN]; // point 2 of the catheter is not valid
    assert!(decode_tip(&s).is_ok());
}

#[test]
fn point_outside_the_image_is_rejected() {
    let mut s = good();
    s.guidewire.points_mm[2] = [250.0, 10.0]; // image is 200 x 150 mm
    let r = rejected(s);
    assert_eq!(
        r,
        Rejection::OutOfImage {
            field: Field::Point {
                device: Device::Guidewire,
                index: 2
            },
            x_mm: 250.0,
            y_mm: 10.0,
            width_mm: 200.0,
            height_mm: 150.0
        }
    );
    let mut s = good();
    s.catheter.points_mm[0] = [10.0, -0.5];
    assert!(matches!(rejected(s), Rejection::OutOfImage { .. }));
}

#[test]
fn validity_mask_with_unknown_bits_is_rejected() {
    let mut s = good();
    s.guidewire.valid_mask = 0b1000_0111;
    assert_eq!(
        rejected(s),
        Rejection::BadValidFlags {
            field: Field::ValidMask(Device::Guidewire),
            mask: 0b1000_0111
        }
    );
}

#[test]
fn validity_mask_with_a_hole_is_rejected() {
    let mut s = good();
    s.catheter.valid_mask = 0b101; // point 2 valid without point 1: not tip-first
    assert_eq!(
        rejected(s),
        Rejection::BadValidFlags {
            field: Field::ValidMask(Device::Catheter),
            mask: 0b101
        }
    );
}

#[test]
fn invalid_source_enum_is_rejected() {
    for value in [0, 4, u32::MAX] {
        let mut s = good();
        s.source = value;
        assert_eq!(
            rejected(s),
            Rejection::InvalidEnum {
                field: Field::Source,
                value
            }
        );
    }
}

#[test]
fn confidence_outside_unit_interval_is_rejected() {
    let mut s = good();
    s.guidewire.confidence = 1.5;
    assert_eq!(
        rejected(s),
        Rejection::ConfidenceOutOfRange {
            field: Field::Confidence(Device::Guidewire),
            value: 1.5
        }
    );
    let mut s = good();
    s.catheter.confidence = f32::NAN;
    assert!(matches!(
        rejected(s),
        Rejection::NonFinite {
            field: Field::Confidence(Device::Catheter),
            ..
        }
    ));
}

#[test]
fn bad_image_size_is_rejected() {
    for (w, h, field, value) in [
        (0.0, 150.0, Field::ImageWidth, 0.0),
        (200.0, -1.0, Field::ImageHeight, -1.0),
        (20_000.0, 150.0, Field::ImageWidth, 20_000.0),
    ] {
        let mut s = good();
        s.image_width_mm = w;
        s.image_height_mm = h;
        assert_eq!(rejected(s), Rejection::BadImageSize { field, value });
    }
    let mut s = good();
    s.image_height_mm = f32::NAN;
    assert!(matches!(
        rejected(s),
        Rejection::NonFinite {
            field: Field::ImageHeight,
            ..
        }
    ));
}

#[test]
fn missing_time_stamp_is_rejected() {
    let mut s = good();
    s.capture_time_ns = 0;
    assert_eq!(rejected(s), Rejection::MissingTime { field: Field::Time });
}

#[test]
fn reserved_bytes_must_be_zero() {
    let mut s = good();
    s.reserved = 1;
    assert_eq!(
        rejected(s),
        Rejection::ReservedNotZero {
            field: Field::Reserved {
                name: "TipSample.reserved",
                offset: 20
            }
        }
    );
    let mut s = good();
    s.catheter.reserved[2] = 9;
    assert_eq!(
        rejected(s),
        Rejection::ReservedNotZero {
            field: Field::Reserved {
                name: "TipSample.catheter.reserved",
                offset: 64 + 25 + 2
            }
        }
    );
}

#[test]
fn reserved_rejection_names_the_message_field_and_offset() {
    let mut s = good();
    s.reserved = 1;
    assert_eq!(
        rejected(s).to_string(),
        "TipSample.reserved (offset 20) must be zero"
    );
    let mut s = good();
    s.guidewire.reserved[0] = 1;
    assert_eq!(
        rejected(s).to_string(),
        "TipSample.guidewire.reserved (offset 57) must be zero"
    );
    let mut c = encode_operator(&Operator {
        sequence: 3,
        issue_time_ns: 99,
        kind: CommandKind::Pause,
        override_velocity: [0.0; 4],
    });
    c.reserved = 7;
    assert_eq!(
        decode_operator(&c).unwrap_err().to_string(),
        "OperatorCommand.reserved (offset 20) must be zero"
    );
}

fn good_command(kind: CommandKind, v: [f32; 4]) -> OperatorCommand {
    encode_operator(&Operator {
        sequence: 3,
        issue_time_ns: 99,
        kind,
        override_velocity: v,
    })
}

#[test]
fn operator_command_with_invalid_kind_is_rejected() {
    let mut c = good_command(CommandKind::Pause, [0.0; 4]);
    c.command = 0;
    assert_eq!(
        decode_operator(&c).unwrap_err(),
        Rejection::InvalidEnum {
            field: Field::Command,
            value: 0
        }
    );
}

#[test]
fn override_velocity_on_pause_is_rejected() {
    let c = good_command(CommandKind::Pause, [0.0, 5.0, 0.0, 0.0]);
    let r = decode_operator(&c).unwrap_err();
    assert_eq!(
        r,
        Rejection::UnexpectedOverride {
            field: Field::OverrideVelocity(1),
            value: 5.0,
            command: "pause"
        }
    );
    assert_eq!(
        r.to_string(),
        "override_velocity[1] = 5 must be zero for a pause command"
    );
}

#[test]
fn non_finite_override_velocity_is_rejected() {
    let c = good_command(
        CommandKind::ManualOverride,
        [0.0, 0.0, f32::NEG_INFINITY, 0.0],
    );
    assert!(matches!(
        decode_operator(&c).unwrap_err(),
        Rejection::NonFinite {
            field: Field::OverrideVelocity(2),
            ..
        }
    ));
    let ok = good_command(CommandKind::ManualOverride, [1.0, 2.0, 3.0, 4.0]);
    assert_eq!(
        decode_operator(&ok).unwrap().override_velocity,
        [1.0, 2.0, 3.0, 4.0]
    );
}

fn good_status() -> ControllerStatus {
    encode_status(&Status {
        sequence: 1,
        step_time_ns: 5,
        active_agent: ActiveAgent::A1,
        sub_task_index: 0,
        mode: ControllerMode::Navigating,
        intermediate_target_mm: [1.0, 2.0],
        last_action: [0.0; 4],
        sample_age_ns: 10,
        safe_state: true,
    })
}

#[test]
fn status_with_invalid_enums_or_bool_is_rejected() {
    let mut s = good_status();
    s.active_agent = 6;
    assert_eq!(
        decode_status(&s).unwrap_err(),
        Rejection::InvalidEnum {
            field: Field::ActiveAgent,
            value: 6
        }
    );
    let mut s = good_status();
    s.mode = 0;
    assert_eq!(
        decode_status(&s).unwrap_err(),
        Rejection::InvalidEnum {
            field: Field::Mode,
            value: 0
        }
    );
    let mut s = good_status();
    s.safe_state = 2;
    assert_eq!(
        decode_status(&s).unwrap_err(),
        Rejection::BadBool {
            field: Field::SafeState,
            value: 2
        }
    );
    let mut s = good_status();
    s.last_action[3] = f32::NAN;
    assert!(matches!(
        decode_status(&s).unwrap_err(),
        Rejection::NonFinite {
            field: Field::LastAction(3),
            ..
        }
    ));
    assert!(decode_status(&good_status()).unwrap().safe_state);
}
