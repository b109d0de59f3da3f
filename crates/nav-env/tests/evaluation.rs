//! `nav_env::eval::Evaluation`: episodes in the stated order with seeds `seed + i`, equal to
//! episodes run one by one; its errors; the report's JSON round trip and format check.

use nav_env::eval::{Controller, EvalError, Evaluation, REPORT_FORMAT, Report, run_episode};
use nav_env::{EnvOptions, Expert, Mode, NavEnv, SubTask, Task};
use vessel_tree::generator::{find_preset, generate_preset};

fn evaluation(agents: &str, episodes: u32) -> Evaluation {
    let tree = generate_preset(&find_preset("patient-01").unwrap()).unwrap();
    let mut options = EnvOptions::evaluation();
    options.limits.max_steps = 60;
    Evaluation {
        agents: agents.to_owned(),
        devices: "realistic".to_owned(),
        options,
        tasks: vec![Task::Sub(SubTask::A3R), Task::Sub(SubTask::A2L)],
        anatomies: vec![("patient-01".to_owned(), tree)],
        episodes,
        seed: 7,
    }
}

#[test]
fn episodes_run_in_order_and_equal_single_episodes() {
    let ev = evaluation("expert", 2);
    let mut seen = Vec::new();
    let report = ev
        .run(|anatomy, r| seen.push((anatomy.to_owned(), r.task.clone(), r.seed)))
        .unwrap();
    let order: Vec<(String, u64)> = seen.iter().map(|(_, t, s)| (t.clone(), *s)).collect();
    assert_eq!(
        order,
        [("A3R", 7), ("A3R", 8), ("A2L", 7), ("A2L", 8)].map(|(t, s)| (t.to_owned(), s))
    );
    assert!(seen.iter().all(|(a, _, _)| a == "patient-01"));
    assert_eq!(report.format, REPORT_FORMAT);
    assert_eq!(report.mode, Mode::Hm);
    assert_eq!(
        (report.seed, report.episodes_per_task, report.max_steps),
        (7, 2, 60)
    );
    assert_eq!(report.walls, "rigid");
    assert!(!report.drive_slip && report.mouth_search);
    assert_eq!(report.summaries.len(), 2);
    // The same episode run by hand.
    let (_, tree) = &ev.anatomies[0];
    let mut env = NavEnv::new(tree.clone(), ev.options.clone()).unwrap();
    let mut expert = Expert::new(ev.options.expert);
    let single = run_episode(
        &mut env,
        Task::Sub(SubTask::A2L),
        8,
        &mut Controller::Expert(&mut expert),
    )
    .unwrap();
    assert_eq!(report.episodes[3], single);
    // JSON round trip.
    let json = serde_json::to_string(&report).unwrap();
    assert_eq!(Report::from_json(&json, "mem").unwrap(), report);
}

#[test]
fn bad_settings_and_reports_are_named_errors() {
    let err = evaluation("expert", 0).run(|_, _| {}).unwrap_err();
    assert!(matches!(err, EvalError::Settings(_)), "{err}");
    let err = evaluation("/no/such/dir", 1).run(|_, _| {}).unwrap_err();
    assert!(
        err.to_string().contains("neither `expert` nor a directory"),
        "{err}"
    );
    let dir = std::env::temp_dir().join(format!("nav-env-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let err = evaluation(dir.to_str().unwrap(), 1)
        .run(|_, _| {})
        .unwrap_err();
    assert!(
        matches!(&err, EvalError::Policy { path, .. } if path.ends_with("A3R.safetensors")),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
    let err = Report::from_json("{}", "r.json").unwrap_err();
    assert!(
        err.to_string()
            .starts_with("r.json: not an `hmmarl eval --json` report")
    );
    let mut v: serde_json::Value =
        serde_json::to_value(evaluation("expert", 1).run(|_, _| {}).unwrap()).unwrap();
    v["format"] = "hmmarl-eval-0".into();
    let err = Report::from_json(&v.to_string(), "old.json").unwrap_err();
    assert!(
        err.to_string().contains("report format `hmmarl-eval-0`"),
        "{err}"
    );
}
