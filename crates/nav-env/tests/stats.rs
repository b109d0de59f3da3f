//! Statistics against hand-computed and tabulated values.

use nav_env::stats::{MeanSd, paired_t_test, student_t_two_tailed, wilson};
use nav_env::{EpisodeEnd, EpisodeRecord, metrics};

#[test]
fn mean_and_sample_sd() {
    let s = MeanSd::of(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
    assert_eq!(s.mean, Some(5.0));
    // sum of squares 32, n - 1 = 7
    assert!((s.sd.unwrap() - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
    assert_eq!((s.n, s.min, s.max), (8, Some(2.0), Some(9.0)));
    assert_eq!(MeanSd::of(&[3.0]).sd, None);
    assert_eq!(MeanSd::of(&[]).mean, None);
    assert_eq!(MeanSd::of(&[]).display(1, 1.0), "-");
    // The study's "98 ± 14" for 49/50 successes.
    let mut v = vec![100.0; 49];
    v.push(0.0);
    assert_eq!(MeanSd::of(&v).display(0, 1.0), "98 ± 14");
}

#[test]
fn wilson_interval_by_hand() {
    // 7/50: centre (0.14 + 1.9208/50) / (1 + 3.8415/50), half-width as in the formula.
    let w = wilson(7, 50);
    assert!((w.low - 0.06953).abs() < 1e-4, "{}", w.low);
    assert!((w.high - 0.26187).abs() < 1e-4, "{}", w.high);
    let all = wilson(50, 50);
    assert_eq!(all.high, 1.0);
    assert!((all.low - 0.92865).abs() < 1e-4, "{}", all.low);
    assert_eq!(wilson(0, 0).rate, 0.0);
}

#[test]
fn student_t_matches_tables() {
    // t(0.975, 10) = 2.228139 -> two-tailed 0.05.
    assert!((student_t_two_tailed(2.228_139, 10.0) - 0.05).abs() < 1e-6);
    // t(0.995, 4) = 4.604095 -> 0.01.
    assert!((student_t_two_tailed(4.604_095, 4.0) - 0.01).abs() < 1e-6);
    // t(0.975, 30) = 2.042272 -> 0.05; t(0.95, 2) = 2.919986 -> 0.10 (NIST/SEMATECH table).
    assert!((student_t_two_tailed(2.042_272, 30.0) - 0.05).abs() < 1e-6);
    assert!((student_t_two_tailed(-2.919_986, 2.0) - 0.10).abs() < 1e-6);
    // df = 1 is Cauchy: p = 1 - (2/pi) atan(t).
    for t in [0.3, 1.0, 7.0] {
        let exact = 1.0 - 2.0 / std::f64::consts::PI * f64::atan(t);
        assert!((student_t_two_tailed(t, 1.0) - exact).abs() < 1e-12);
    }
    assert_eq!(student_t_two_tailed(0.0, 5.0), 1.0);
    // Large df tends to the normal: 1.959964 -> 0.05.
    assert!((student_t_two_tailed(1.959_964, 1e7) - 0.05).abs() < 1e-5);
    // Far tails stay resolved instead of cancelling to 0: t = 40, df = 10 is I_x(5, 1/2) at
    // x = 10/1610, 2.280858e-12 by its power series (x^a / B(a, b) sum (1-b)_n x^n / (n! (a+n))).
    let far = student_t_two_tailed(40.0, 10.0);
    assert!((far / 2.280_858e-12 - 1.0).abs() < 1e-5, "{far}");
    assert_eq!(student_t_two_tailed(f64::INFINITY, 3.0), 0.0);
}

#[test]
fn paired_t_test_by_hand() {
    // d = [1, 2, 3, 4, 5] -> mean 3, sd sqrt(2.5), t = 3 / (sqrt(2.5)/sqrt(5)) = 3 sqrt(2).
    let a = [11.0, 12.0, 13.0, 14.0, 15.0];
    let b = [10.0; 5];
    let r = paired_t_test(&a, &b).unwrap();
    assert!((r.t - 3.0 * 2f64.sqrt()).abs() < 1e-12);
    assert_eq!(r.df, 4.0);
    // Two-tailed p for t = 4.2426, df = 4: 0.013236 (tables / scipy).
    assert!((r.p - 0.013_236).abs() < 2e-6, "{}", r.p);
    // Symmetric in sign.
    assert!((paired_t_test(&b, &a).unwrap().p - r.p).abs() < 1e-15);
    assert_eq!(paired_t_test(&a, &a).unwrap().p, 1.0);
    assert!(paired_t_test(&a, &b[..4]).is_err());
    assert!(paired_t_test(&a[..1], &b[..1]).is_err());
}

fn record(
    task: &str,
    seed: u64,
    success: bool,
    steps: u32,
    ratio: f64,
    force: f64,
) -> EpisodeRecord {
    EpisodeRecord {
        task: task.into(),
        anatomy: "p1".into(),
        seed,
        end: if success {
            EpisodeEnd::Success
        } else {
            EpisodeEnd::Timeout
        },
        steps,
        procedure_time_s: steps as f64 / 7.5,
        initial_path_mm: 100.0,
        remaining_path_mm: if success { 0.0 } else { 100.0 * ratio },
        max_wall_force_n: force,
        switches: 1,
        localisation_agreement: 1.0,
        final_observation: None,
    }
}

#[test]
fn summary_follows_the_study_conventions() {
    let rs = vec![
        record("A12R", 0, true, 75, 0.0, 0.2),
        record("A12R", 1, true, 150, 0.0, 0.4),
        record("A12R", 2, false, 1500, 0.4, 0.6),
        record("A12R", 3, false, 1500, 0.6, 0.8),
    ];
    let s = &metrics::summarise(&rs)[0];
    assert_eq!(s.episodes, 4);
    assert_eq!(s.success.successes, 2);
    assert_eq!(s.success_pct.mean, Some(50.0));
    // PT over successful episodes only: 10 s and 20 s.
    assert_eq!(s.procedure_time_s.mean, Some(15.0));
    // PR over failed episodes only: 40 % and 60 %.
    assert!((s.path_ratio_pct.mean.unwrap() - 50.0).abs() < 1e-12);
    assert!((s.max_wall_force_n.mean.unwrap() - 0.5).abs() < 1e-12);
    let table = metrics::markdown_table(&metrics::summarise(&rs));
    let rows = markdown_cells(&table);
    assert_eq!(
        rows[0][..4],
        ["Task", "Anatomies", "Episodes", "SR (%)"],
        "{table}"
    );
    assert_eq!(
        rows[1][..5],
        ["A12R", "p1", "4", "50 ± 58", "15-85"],
        "{table}"
    );
    assert_eq!(rows.len(), 2, "{table}");
}

/// The cells of a GitHub Markdown pipe table, header first; panics unless every line is a row
/// of the header's width and the second line is the `---` delimiter row, which is what a
/// Markdown renderer needs to see a table.
fn markdown_cells(table: &str) -> Vec<Vec<String>> {
    let split = |line: &str| -> Vec<String> {
        let inner = line
            .strip_prefix('|')
            .and_then(|l| l.strip_suffix('|'))
            .unwrap_or_else(|| panic!("not a table row: {line:?}"));
        inner.split('|').map(|c| c.trim().to_owned()).collect()
    };
    let lines: Vec<&str> = table.lines().collect();
    assert!(table.ends_with('\n'), "{table:?}");
    let header = split(lines[0]);
    let delimiter = split(lines[1]);
    assert_eq!(delimiter.len(), header.len(), "{table}");
    assert!(
        delimiter
            .iter()
            .all(|c| !c.is_empty() && c.chars().all(|ch| ch == '-' || ch == ':')),
        "{table}"
    );
    let mut rows = vec![header];
    for line in &lines[2..] {
        let row = split(line);
        assert_eq!(row.len(), rows[0].len(), "{table}");
        rows.push(row);
    }
    rows
}

#[test]
fn comparison_pairs_by_seed() {
    let a: Vec<_> = (0..6)
        .map(|s| record("A23R", s, true, 100 + 10 * s as u32, 0.0, 0.3))
        .collect();
    let mut b: Vec<_> = (0..6)
        .map(|s| record("A23R", s, s % 2 == 0, 200, 0.5, 0.3))
        .collect();
    let c = metrics::compare(&a, &b).unwrap();
    assert_eq!(c[0].pairs, 6);
    // Success diffs [0, 100, 0, 100, 0, 100]: mean 50, sd 54.77, t = 2.236, df 5 -> p 0.0756.
    let sr = c[0].success.unwrap();
    assert!((sr.p - 0.0756).abs() < 1e-3, "{}", sr.p);
    // PT only where both succeeded: seeds 0, 2, 4.
    assert_eq!(c[0].procedure_time.unwrap().n, 3);
    // No pair failed in both.
    assert!(c[0].path_ratio.is_none());
    let rows = markdown_cells(&metrics::comparison_table(&c));
    assert_eq!(rows[0][..3], ["Task", "Pairs", "SR diff (pp)"]);
    assert_eq!(rows[1][..4], ["A23R", "6", "+50", "0.076"]);
    b.pop();
    assert!(metrics::compare(&a, &b).is_err());
}
