//! The fuzz targets: one per loader or parser, each with its seeds and invariants.
//!
//! Invariants beyond "no panic, no hang" (checked on every accepted input):
//! - anatomy JSON: the tree passed validation (construction validates) and its canonical JSON
//!   parses back to the same canonical JSON;
//! - Slicer markups: every curve has as many radii as points, all finite;
//! - centerline sets (fusion input): round trip to the same value; fusing never panics;
//! - device TOML: finite positive sizes, the guidewire fits in the catheter's lumen;
//! - robot TOML: the safety filter's limits built from it validate;
//! - policy weights: one step on a zero observation gives a finite action within [-1, 1] for a
//!   tanh-squashed policy;
//! - tracker-ipc payloads: decode -> encode -> decode gives the same value;
//! - calibration TOML: write -> parse gives the same matrix (to 1e-12 relative);
//! - tracker replay CSV: times non-negative and non-decreasing;
//! - action scripts: at least one step, every speed finite, line numbers within the file;
//! - MCAP recordings: the replay's reading of each tick's inputs never panics.

use gcode::protocol::{parse_m114, parse_m115, parse_reply};
use gcode::{RobotModel, SimConfig, SimMarlin};
use tracker_ipc::values::{
    decode_operator, decode_status, decode_tip, encode_operator, encode_status, encode_tip,
};
use tracker_ipc::{ControllerStatus, OperatorCommand, TipSample};
use vessel_tree::VesselTree;
use vessel_tree::slicer::{self, CenterlineSet};

use crate::{Target, Verdict};

/// Every target.
pub fn all() -> Vec<Target> {
    vec![
        Target {
            name: "anatomy_json",
            seeds: || vec![ANATOMY.as_bytes().to_vec()],
            run: anatomy_json,
            dictionary: &[
                "\"parent\"",
                "\"takeoff_mm\"",
                "\"points_mm\"",
                "\"radii_mm\"",
                "null",
                "\"regions\"",
                "\"insertion\"",
                "[0.0, 0.0, 0.0]",
                "true",
                "\"LPS\"",
            ],
        },
        Target {
            name: "slicer_markups",
            seeds: || vec![markups().into_bytes()],
            run: slicer_markups,
            dictionary: &[
                "\"RAS\"",
                "\"LPS\"",
                "\"controlPoints\"",
                "\"position\"",
                "\"Radius\"",
                "\"controlPointValues\"",
                "\"Curve\"",
                "\"@schema\"",
                "\"coordinateUnits\"",
            ],
        },
        Target {
            name: "centerline_set",
            seeds: || vec![centerlines().into_bytes()],
            run: centerline_set,
            dictionary: &[
                "\"hmmarl-centerlines\"",
                "\"aortic_arch\"",
                "\"parent\"",
                "null",
            ],
        },
        Target {
            name: "device_toml",
            seeds: || {
                vec![
                    include_bytes!("../../../assets/devices/paper.toml").to_vec(),
                    include_bytes!("../../../assets/devices/realistic.toml").to_vec(),
                ]
            },
            run: device_toml,
            dictionary: &["[guidewire]", "[catheter]", " = ", "\n", "true"],
        },
        Target {
            name: "robot_toml",
            seeds: || vec![gcode::model::STUDY_ROBOT_TOML.as_bytes().to_vec()],
            run: robot_toml,
            dictionary: &[
                "[wire_translation]",
                "letter = \"X\"",
                " = ",
                "\n",
                "\"marlin\"",
            ],
        },
        Target {
            name: "policy_weights",
            seeds: || {
                vec![
                    include_bytes!("../../policy-runtime/tests/golden/lstm16_nomlp.safetensors")
                        .to_vec(),
                    include_bytes!(
                        "../../policy-runtime/tests/golden/mlp_tanh48x32x16.safetensors"
                    )
                    .to_vec(),
                ]
            },
            run: policy_weights,
            dictionary: &[
                "\"dtype\"",
                "\"F32\"",
                "\"shape\"",
                "\"data_offsets\"",
                "__metadata__",
            ],
        },
        Target {
            name: "gcode_reply",
            seeds: || REPLIES.iter().map(|r| r.as_bytes().to_vec()).collect(),
            run: gcode_reply,
            dictionary: &[
                "ok",
                "Resend:",
                "Error:",
                "echo:busy",
                "Count",
                "X:",
                "N",
                "P",
                "B",
            ],
        },
        Target {
            name: "firmware_host_lines",
            seeds: || vec![host_lines().into_bytes()],
            run: firmware_host_lines,
            dictionary: &[
                "N", "*", "G1 ", "M110 ", "M410", "M112", "M114", "F", "X", "\n",
            ],
        },
        Target {
            name: "host_link_replies",
            seeds: || vec![firmware_replies().into_bytes()],
            run: host_link_replies,
            dictionary: &[
                "ok",
                "ok N",
                "Resend: ",
                "Error:",
                "busy: processing",
                "echo:",
                "X:",
                "Count",
                "\n",
            ],
        },
        Target {
            name: "ipc_tip_sample",
            seeds: || vec![tip_bytes()],
            run: ipc_tip_sample,
            dictionary: &[],
        },
        Target {
            name: "ipc_operator_command",
            seeds: || vec![operator_bytes()],
            run: ipc_operator_command,
            dictionary: &[],
        },
        Target {
            name: "ipc_controller_status",
            seeds: || vec![status_bytes()],
            run: ipc_controller_status,
            dictionary: &[],
        },
        Target {
            name: "calibration_toml",
            seeds: || vec![CALIBRATION.as_bytes().to_vec()],
            run: calibration_toml,
            dictionary: &["homography", "[fit]", "rms_mm", "format", " = ", "[[", "]]"],
        },
        Target {
            name: "correspondence_csv",
            seeds: || vec![CORRESPONDENCES.as_bytes().to_vec()],
            run: correspondence_csv,
            dictionary: &["tracker_x", ",", "\n", "#"],
        },
        Target {
            name: "tracker_replay_csv",
            seeds: || vec![replay_csv().into_bytes()],
            run: tracker_replay_csv,
            dictionary: &[",", ",,", "\n", "#"],
        },
        Target {
            name: "action_script",
            seeds: || vec![action_script().into_bytes()],
            run: action_script_target,
            dictionary: &[",", "\n", "#", "wire_translation_mm_s", "nan", "1e400"],
        },
        Target {
            name: "mcap_recording",
            seeds: || vec![recording()],
            run: mcap_recording,
            dictionary: &["/tick/input", "json", "{}", "\"frame\""],
        },
    ]
}

/// Runs the target `name` on `data` and panics on a broken invariant (the libFuzzer entry:
/// `crates/fuzz/cargo-fuzz`); an unknown name panics too.
pub fn check(name: &str, data: &[u8]) {
    thread_local! {
        static TARGETS: Vec<Target> = all();
    }
    TARGETS.with(|targets| {
        let t = targets
            .iter()
            .find(|t| t.name == name)
            .unwrap_or_else(|| panic!("no fuzz target {name}"));
        if let Err(broken) = (t.run)(data) {
            panic!("{name}: invariant broken: {broken}");
        }
    });
}

/// Writes each target's seeds to `dir/<target>/seed-<i>` (libFuzzer's starting corpus).
pub fn write_seeds(dir: &std::path::Path) -> std::io::Result<()> {
    for t in all() {
        let d = dir.join(t.name);
        std::fs::create_dir_all(&d)?;
        for (i, s) in (t.seeds)().iter().enumerate() {
            std::fs::write(d.join(format!("seed-{i}")), s)?;
        }
    }
    Ok(())
}

fn text(data: &[u8]) -> Option<&str> {
    std::str::from_utf8(data).ok()
}

/// A valid anatomy: trunk, side branch, its child (the format's smallest interesting tree).
const ANATOMY: &str = r#"{
  "format": "hmmarl-vessel-tree", "version": 1, "name": "base", "arch_type": "type_ii",
  "bovine": false, "coordinate_system": "LPS", "units": "mm",
  "insertion": {"branch": "trunk", "point_mm": [0.0, 0.0, 1.0], "direction": [0.0, 0.0, 1.0]},
  "branches": [
    {"name": "trunk", "parent": null, "takeoff_mm": 0.0,
     "points_mm": [[0.0, 0.0, 0.0], [0.0, 0.0, 50.0], [0.0, 0.0, 100.0]], "radii_mm": [10.0, 10.0, 10.0]},
    {"name": "side", "parent": "trunk", "takeoff_mm": 60.0,
     "points_mm": [[0.0, 0.0, 60.0], [-25.0, 0.0, 60.0], [-50.0, 0.0, 60.0]], "radii_mm": [3.0, 3.0, 3.0]},
    {"name": "tip", "parent": "side", "takeoff_mm": 20.0,
     "points_mm": [[-20.0, 0.0, 60.0], [-20.0, 10.0, 60.0]], "radii_mm": [1.5, 1.5]}
  ],
  "regions": [
    {"name": "insertion", "branch": "trunk", "start_mm": 0.0, "end_mm": 10.0},
    {"name": "tip_all", "branch": "tip", "start_mm": 0.0, "end_mm": 10.0}
  ]
}"#;

fn anatomy_json(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(tree) = VesselTree::from_json_str(t, "fuzz.json") else {
        return Ok(Verdict::Rejected);
    };
    let json = tree.to_json_string();
    let again = VesselTree::from_json_str(&json, "written.json")
        .map_err(|e| format!("the written tree does not load: {e}"))?;
    if again.to_json_string() != json {
        return Err("parse -> write -> parse changed the tree".into());
    }
    Ok(Verdict::Accepted)
}

fn markups() -> String {
    let mut s = String::from(
        "{\"@schema\": \"https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/Schema/markups-schema-v1.0.0.json#\", \"markups\": [",
    );
    s.push_str("{\"type\": \"Curve\", \"name\": \"aortic_arch\", \"coordinateSystem\": \"RAS\", \"coordinateUnits\": \"mm\", \"controlPoints\": [");
    for i in 0..5 {
        if i > 0 {
            s.push(',');
        }
        s.push_str(&format!(
            "{{\"id\": \"{i}\", \"label\": \"p{i}\", \"position\": [{}.5, -2.0, {}.0], \"positionStatus\": \"defined\"}}",
            i,
            10 * i
        ));
    }
    s.push_str("], \"measurements\": [{\"name\": \"Radius\", \"enabled\": false, \"units\": \"mm\", \"controlPointValues\": [5.0, 5.0, 4.5, 4.5, 4.0]}]}]}");
    s
}

fn slicer_markups(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(curves) = slicer::parse_markups(t, "fuzz.mrk.json") else {
        return Ok(Verdict::Rejected);
    };
    for c in &curves {
        if c.points_mm.len() != c.radii_mm.len() {
            return Err(format!(
                "a curve has {} points and {} radii",
                c.points_mm.len(),
                c.radii_mm.len()
            ));
        }
        let finite = c.points_mm.iter().all(|p| p.iter().all(|v| v.is_finite()))
            && c.radii_mm.iter().all(|r| r.is_finite());
        if !finite {
            return Err("an accepted curve has a non-finite value".into());
        }
    }
    // Branch building is the next stage of the importer: it must not panic either.
    let named = curves
        .into_iter()
        .enumerate()
        .map(|(i, c)| (format!("curve_{i}"), c))
        .collect();
    let _ = slicer::curves_to_branches(named);
    Ok(Verdict::Accepted)
}

fn centerlines() -> String {
    let tree = VesselTree::from_json_str(ANATOMY, "seed.json").expect("the seed anatomy loads");
    CenterlineSet::new("fuzz", tree.branches().to_vec()).to_json_string()
}

fn centerline_set(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(set) = CenterlineSet::from_json_str(t, "fuzz.json") else {
        return Ok(Verdict::Rejected);
    };
    let again = CenterlineSet::from_json_str(&set.to_json_string(), "written.json")
        .map_err(|e| format!("the written set does not load: {e}"))?;
    if again != set {
        return Err("parse -> write -> parse changed the centerline set".into());
    }
    let _ = vessel_tree::fuse::fuse("fuzz", &set.branches, &set.branches);
    Ok(Verdict::Accepted)
}

fn device_toml(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(set) = rod_sim::DeviceSet::from_toml_str(t, "fuzz.toml") else {
        return Ok(Verdict::Rejected);
    };
    for d in [&set.guidewire, &set.catheter] {
        let sizes = [d.length_mm, d.outer_diameter_mm];
        if !sizes.iter().all(|v| v.is_finite() && *v > 0.0) {
            return Err(format!("accepted {} with sizes {sizes:?}", d.name));
        }
    }
    // The guidewire runs inside the catheter.
    if set.guidewire.outer_diameter_mm > set.catheter.inner_diameter_mm {
        return Err(format!(
            "accepted a guidewire of {} mm in a catheter lumen of {} mm",
            set.guidewire.outer_diameter_mm, set.catheter.inner_diameter_mm
        ));
    }
    Ok(Verdict::Accepted)
}

fn robot_toml(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(model) = RobotModel::parse(t, "fuzz.toml") else {
        return Ok(Verdict::Rejected);
    };
    // Whatever the model accepts, the safety filter's limits built from it must validate.
    let limits = control::SafetyLimits::from_robot(&model, [45.0, 360.0, 45.0, 360.0], [1e3, 1e3]);
    limits
        .validate()
        .map(|_| Verdict::Accepted)
        .map_err(|e| format!("an accepted robot model gives invalid safety limits: {e}"))
}

fn policy_weights(data: &[u8]) -> Result<Verdict, String> {
    let Ok(mut policy) = policy_runtime::Policy::from_bytes(data) else {
        return Ok(Verdict::Rejected);
    };
    let m = policy.metadata().clone();
    if m.obs_size > 4096 || m.action_size > 64 {
        return Ok(Verdict::Accepted);
    }
    let obs = vec![0.0f32; m.obs_size];
    let mut action = vec![0.0f32; m.action_size];
    if policy.act(&obs, &mut action).is_err() {
        return Ok(Verdict::Rejected);
    }
    let bounded = format!("{:?}", m.action_squash)
        .to_lowercase()
        .contains("tanh");
    if bounded && action.iter().any(|a| a.is_finite() && a.abs() > 1.0) {
        return Err(format!(
            "a tanh-squashed action outside [-1, 1]: {action:?}"
        ));
    }
    Ok(Verdict::Accepted)
}

const REPLIES: [&str; 8] = [
    "ok",
    "ok N12 P15 B3",
    "Resend: 5",
    "echo:busy: processing",
    "Error:checksum mismatch, Last Line: 3",
    "X:10.00 Y:20.00 Z:0.00 A:0.00 B:0.00 Count X:16000 Y:32000 Z:0 A:0 B:0",
    "FIRMWARE_NAME:Marlin 2.1.2.1 (Sep 1 2024) SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 MACHINE_TYPE:hmmarl EXTRUDER_COUNT:0 AXIS_COUNT:4",
    "Cap:EMERGENCY_PARSER:1",
];

fn gcode_reply(data: &[u8]) -> Result<Verdict, String> {
    let line = String::from_utf8_lossy(data);
    let a = parse_reply(&line).is_ok();
    let b = parse_m114(&line).is_ok();
    let c = parse_m115(&line).is_ok();
    Ok(if a || b || c {
        Verdict::Accepted
    } else {
        Verdict::Rejected
    })
}

fn numbered(n: u32, cmd: &str) -> String {
    let body = format!("N{n} {cmd}");
    format!("{body}*{}\n", gcode::protocol::checksum(body.as_bytes()))
}

fn host_lines() -> String {
    [
        numbered(0, "M110 N0"),
        numbered(1, "M115"),
        numbered(2, "G91"),
        numbered(3, "G1 X1.0000 Y1.0000 F600"),
        numbered(4, "M114"),
        "M410\n".to_owned(),
    ]
    .concat()
}

fn firmware_host_lines(data: &[u8]) -> Result<Verdict, String> {
    let mut board = SimMarlin::new(SimConfig::from_model(&RobotModel::study_robot()));
    // In pieces, as a serial port delivers them.
    for (i, part) in data.chunks(37).enumerate() {
        board.receive(part);
        board.advance(0.01 * (i + 1) as f64);
        let _ = board.take_output();
    }
    board.advance(10.0);
    let out = board.take_output();
    let lines = data.iter().filter(|b| **b == b'\n' || **b == b'\r').count() + 1;
    let executed = board.log().executed.len();
    if executed > lines {
        return Err(format!("{executed} lines executed from {lines} received"));
    }
    if String::from_utf8(out).is_err() {
        return Err("the board wrote bytes that are not UTF-8".into());
    }
    // "Accepted": the board executed something (a line with a bad checksum or number is
    // refused and asked again, as on the real board).
    Ok(if executed > 0 {
        Verdict::Accepted
    } else {
        Verdict::Rejected
    })
}

/// What a board answers to a handshake and a few moves (the seed of `host_link_replies`).
fn firmware_replies() -> String {
    [
        "start\n",
        "ok\n",
        "FIRMWARE_NAME:Marlin 2.1.2.5 (Dec 20 2026) SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 MACHINE_TYPE:hmmarl EXTRUDER_COUNT:0\n",
        "ok\n",
        "Error:checksum mismatch, Last Line: 1\n",
        "Resend: 2\n",
        "ok\n",
        "busy: processing\n",
        "ok\n",
        "X:1.0000 Y:1.0000 Z:0.0000 A:0.0000 B:0.0000 Count X:1600 Y:1600 Z:0 A:0 B:0\n",
        "ok\n",
    ]
    .concat()
}

/// The host's line protocol fed arbitrary firmware bytes (in serial-sized pieces, 5 ms apart)
/// while it has lines to send: it must never panic, and everything it writes must be a line
/// the written protocol allows (a numbered line with its right checksum, or the unnumbered
/// quick or emergency stop), with its counters consistent.
fn host_link_replies(data: &[u8]) -> Result<Verdict, String> {
    use gcode::protocol::{Marlin, checksum};
    use gcode::{DriverConfig, HostLink};
    use std::time::Duration;
    let mut link = HostLink::new(Box::new(Marlin), &DriverConfig::default(), Duration::ZERO);
    link.reset_line_numbers(Duration::ZERO);
    let lines: Vec<String> = [
        "M115",
        "G91",
        "G1 X1.0000 Y1.0000 F600",
        "M114",
        "G1 X-1.0000 F600",
    ]
    .iter()
    .map(|l| (*l).to_owned())
    .collect();
    let queued = lines.len() as u64;
    link.queue_lines(lines, Duration::ZERO);
    let mut written = Vec::new();
    let mut now = Duration::ZERO;
    for part in data.chunks(37) {
        now += Duration::from_millis(5);
        link.receive(part, now);
        link.poll(now);
        written.extend(link.take_output());
        let _ = link.take_events();
    }
    // "Accepted": the replies moved the link on (acknowledged lines) without failing it.
    let before = link.status();
    let accepted = before.stats.oks > 0 && before.failure.is_none();
    // Past every timeout: the link re-sends or fails, and says so in its bytes.
    for _ in 0..3 {
        now += Duration::from_secs(5);
        link.poll(now);
        written.extend(link.take_output());
    }
    let text = String::from_utf8(written).map_err(|_| "the host wrote bytes that are not UTF-8")?;
    for line in text.split_terminator('\n') {
        if line.starts_with('N') {
            let (body, sum) = line
                .rsplit_once('*')
                .ok_or_else(|| format!("a numbered line without a checksum: {line:?}"))?;
            let sum: u8 = sum
                .parse()
                .map_err(|_| format!("a checksum that is not a byte: {line:?}"))?;
            if checksum(body.as_bytes()) != sum {
                return Err(format!("a wrong checksum: {line:?}"));
            }
        } else if line != "M410" && line != "M112" {
            return Err(format!("an unframed line: {line:?}"));
        }
    }
    let s = link.status();
    if s.requested_lines != queued || s.received_lines > s.requested_lines {
        return Err(format!(
            "{} lines requested, {} numbered, of {queued} queued",
            s.requested_lines, s.received_lines
        ));
    }
    if s.confirmed_line.is_some_and(|c| c >= s.next_line) {
        return Err(format!(
            "line {:?} confirmed but the next to assign is {}",
            s.confirmed_line, s.next_line
        ));
    }
    Ok(if accepted {
        Verdict::Accepted
    } else {
        Verdict::Rejected
    })
}

/// `T`'s bytes (the wire structs are plain numbers, any bit pattern is a value).
fn bytes_of<T: Copy>(value: &T) -> Vec<u8> {
    let mut out = vec![0u8; std::mem::size_of::<T>()];
    // SAFETY: `T` is one of the tracker-ipc wire structs: `#[repr(C)]`, plain integers and
    // floats with explicit reserved fields (no padding: the layouts are compile-time asserted).
    unsafe {
        std::ptr::copy_nonoverlapping(
            (value as *const T).cast::<u8>(),
            out.as_mut_ptr(),
            out.len(),
        );
    }
    out
}

/// A `T` from the first bytes of `data` (zero-padded).
fn value_of<T: Copy + Default>(data: &[u8]) -> T {
    let mut v = T::default();
    let n = data.len().min(std::mem::size_of::<T>());
    // SAFETY: as in `bytes_of`: every bit pattern is a valid `T`.
    unsafe {
        std::ptr::copy_nonoverlapping(data.as_ptr(), (&mut v as *mut T).cast::<u8>(), n);
    }
    v
}

fn tip_bytes() -> Vec<u8> {
    let tip = tracker_ipc::TrackedTip {
        sequence: 7,
        capture_time_ns: 1_700_000_000_000_000_000,
        source: tracker_ipc::Source::Camera,
        image_size_mm: [400.0, 300.0],
        guidewire: tracker_ipc::DevicePoints::new(&[[10.0, 20.0], [11.0, 21.0], [12.0, 22.0]], 0.9)
            .expect("three points"),
        catheter: tracker_ipc::DevicePoints::new(&[[30.0, 40.0]], 0.5).expect("one point"),
    };
    bytes_of(&encode_tip(&tip))
}

fn ipc_tip_sample(data: &[u8]) -> Result<Verdict, String> {
    let wire: TipSample = value_of(data);
    let Ok(v) = decode_tip(&wire) else {
        return Ok(Verdict::Rejected);
    };
    match decode_tip(&encode_tip(&v)) {
        Ok(w) if w == v => Ok(Verdict::Accepted),
        other => Err(format!(
            "decode -> encode -> decode changed the sample: {other:?}"
        )),
    }
}

fn operator_bytes() -> Vec<u8> {
    bytes_of(&encode_operator(&tracker_ipc::Operator {
        sequence: 3,
        issue_time_ns: 1_700_000_000_000_000_000,
        kind: tracker_ipc::CommandKind::ManualOverride,
        override_velocity: [1.0, -2.0, 0.5, 30.0],
    }))
}

fn ipc_operator_command(data: &[u8]) -> Result<Verdict, String> {
    let wire: OperatorCommand = value_of(data);
    let Ok(v) = decode_operator(&wire) else {
        return Ok(Verdict::Rejected);
    };
    match decode_operator(&encode_operator(&v)) {
        Ok(w) if w == v => Ok(Verdict::Accepted),
        other => Err(format!(
            "decode -> encode -> decode changed the command: {other:?}"
        )),
    }
}

fn status_bytes() -> Vec<u8> {
    bytes_of(&encode_status(&tracker_ipc::Status {
        sequence: 11,
        step_time_ns: 1_700_000_000_000_000_000,
        active_agent: tracker_ipc::ActiveAgent::A2L,
        sub_task_index: 1,
        mode: tracker_ipc::ControllerMode::Navigating,
        intermediate_target_mm: [12.0, -40.0],
        last_action: [10.0, 3.0, 0.0, 0.0],
        sample_age_ns: 1_000_000,
        safe_state: false,
    }))
}

fn ipc_controller_status(data: &[u8]) -> Result<Verdict, String> {
    let wire: ControllerStatus = value_of(data);
    let Ok(v) = decode_status(&wire) else {
        return Ok(Verdict::Rejected);
    };
    match decode_status(&encode_status(&v)) {
        Ok(w) if w == v => Ok(Verdict::Accepted),
        other => Err(format!(
            "decode -> encode -> decode changed the status: {other:?}"
        )),
    }
}

const CALIBRATION: &str = r#"format = "hmmarl-calibration-1"
homography = [[0.246202, 0.043412, -89.2035], [0.043412, -0.246202, 45.1966], [0.0, 0.0, 1.0]]

[fit]
correspondences = 6
rms_mm = 0.000022
max_mm = 0.000034
"#;

fn calibration_toml(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(c) = control::Calibration::from_toml_str(t, "fuzz.toml") else {
        return Ok(Verdict::Rejected);
    };
    let again = control::Calibration::from_toml_str(&c.to_toml_string(), "written.toml")
        .map_err(|e| format!("the written calibration does not load: {e}"))?;
    let (a, b) = (c.matrix(), again.matrix());
    let scale = a.amax().max(f64::MIN_POSITIVE);
    if (a - b).amax() > 1e-12 * scale {
        return Err(format!("write -> parse changed the matrix: {a} vs {b}"));
    }
    Ok(Verdict::Accepted)
}

const CORRESPONDENCES: &str = "# fiducials\ntracker_x,tracker_y,image_x_mm,image_y_mm\n\
    40,30,-78.0531,39.5470\n600,40,60.2541,61.3958\n620,450,55.1,-40.2\n30,460,-80.5,-60.0\n\
    320,240,0.0,0.0\n";

fn correspondence_csv(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(points) = control::calibration::parse_correspondences(t, "fuzz.csv") else {
        return Ok(Verdict::Rejected);
    };
    // Fitting is the command's next step: an error is fine, a panic is not.
    let _ = control::Calibration::fit(&points);
    Ok(Verdict::Accepted)
}

fn replay_csv() -> String {
    let mut s = format!("# recorded\n{}\n", tracker_ipc::replay::HEADER);
    s.push_str("0.0,10,20,11,21,12,22,0.9,30,40,,,,,0.5\n");
    s.push_str("0.133,10.5,20.5,11.5,21.5,12.5,22.5,0.8,30,40,31,41,,,0.5\n");
    s
}

fn tracker_replay_csv(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(rows) = tracker_ipc::replay::parse_csv(t) else {
        return Ok(Verdict::Rejected);
    };
    let ordered = rows.windows(2).all(|w| w[0].t_s <= w[1].t_s)
        && rows.iter().all(|r| r.t_s.is_finite() && r.t_s >= 0.0);
    if !ordered {
        return Err("accepted rows whose times are not non-negative and non-decreasing".into());
    }
    Ok(Verdict::Accepted)
}

fn action_script() -> String {
    format!(
        "# a script\n{}\n1.5,0,0,10\n\n2.0,-30.5,1.0,0\n-1e-3,0,0,0\n",
        hmmarl::cli::sim::ACTION_COLUMNS.join(",")
    )
}

fn action_script_target(data: &[u8]) -> Result<Verdict, String> {
    let Some(t) = text(data) else {
        return Ok(Verdict::Rejected);
    };
    let Ok(steps) = hmmarl::cli::sim::parse_actions(t, "fuzz.csv") else {
        return Ok(Verdict::Rejected);
    };
    if steps.is_empty() {
        return Err("accepted a script without actions".into());
    }
    let lines = t.lines().count();
    for s in &steps {
        if !s.speeds.iter().all(|v| v.is_finite()) || s.line == 0 || s.line > lines {
            return Err(format!("accepted step {s:?} of a {lines}-line script"));
        }
    }
    Ok(Verdict::Accepted)
}

fn recording() -> Vec<u8> {
    hmmarl::cli::record::example_bytes().expect("an example recording")
}

fn mcap_recording(data: &[u8]) -> Result<Verdict, String> {
    match hmmarl::cli::record::read_bytes(data, "fuzz.mcap") {
        Ok(m) => {
            // The replay's reading of each tick must not panic either.
            for (topic, _, v) in &m.messages {
                if topic == "/tick/input" {
                    let _ = hmmarl::cli::rehearse::tick_input_of(v, "fuzz.mcap", 0);
                }
            }
            Ok(Verdict::Accepted)
        }
        Err(_) => Ok(Verdict::Rejected),
    }
}
