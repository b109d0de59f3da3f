//! Region sampling: deterministic from the seed, within the interval, typed error otherwise.

mod core_support;

use vessel_tree::QueryError;

#[test]
fn sampling_is_deterministic_and_within_bounds() {
    let t = core_support::realistic_tree();
    for name in [
        "insertion",
        "descending_aorta",
        "rcca",
        "lcca",
        "rica",
        "lica",
    ] {
        let region = t.region(name).unwrap().clone();
        let branch = t.branch_id(&region.branch).unwrap();
        let a = t.sample_region(name, 20, 7).unwrap();
        let b = t.sample_region(name, 20, 7).unwrap();
        assert_eq!(a.len(), 20);
        // Same seed, same bits.
        let bits = |v: &[vessel_tree::TreeLocation]| {
            v.iter()
                .map(|l| l.arclength_mm.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&a), bits(&b));
        for l in &a {
            assert_eq!(l.branch, branch);
            assert!(
                l.arclength_mm >= region.start_mm && l.arclength_mm <= region.end_mm,
                "{name}: {l:?}"
            );
            // The sampled location is a point on the centerline inside the lumen.
            let (p, _) = t.location_point(l);
            assert!(t.inside_lumen(&p));
        }
        // Another seed gives other points.
        assert_ne!(bits(&a), bits(&t.sample_region(name, 20, 8).unwrap()));
        // A prefix of a longer draw.
        assert_eq!(bits(&a[..5]), bits(&t.sample_region(name, 5, 7).unwrap()));
    }
}

#[test]
fn samples_spread_over_the_interval() {
    let t = core_support::realistic_tree();
    let region = t.region("descending_aorta").unwrap().clone();
    let samples = t.sample_region("descending_aorta", 2000, 1).unwrap();
    let span = region.end_mm - region.start_mm;
    // Ten equal bins, each should hold about 200 samples.
    let mut bins = [0usize; 10];
    for l in &samples {
        let k = (((l.arclength_mm - region.start_mm) / span) * 10.0).floor() as usize;
        bins[k.min(9)] += 1;
    }
    for (k, &n) in bins.iter().enumerate() {
        assert!((140..=260).contains(&n), "bin {k} holds {n} of 2000");
    }
}

#[test]
fn golden_first_samples() {
    // Pins the sampling stream (ChaCha8, seed_from_u64, top 53 bits): changing it changes every
    // task's start and target points, so it must be deliberate.
    let t = core_support::y_tree();
    let s = t.sample_region("right_mid", 3, 42).unwrap();
    let got: Vec<String> = s
        .iter()
        .map(|l| format!("{:.12}", l.arclength_mm))
        .collect();
    assert_eq!(got, GOLDEN);
}

const GOLDEN: [&str; 3] = ["23.637923846133", "29.005508153450", "18.550328057130"];

#[test]
fn unknown_region_is_an_error() {
    let t = core_support::y_tree();
    assert_eq!(
        t.sample_region("lica", 3, 1),
        Err(QueryError::UnknownRegion("lica".into()))
    );
    assert_eq!(
        QueryError::UnknownRegion("lica".into()).to_string(),
        "unknown region \"lica\""
    );
    assert!(t.sample_region("right_mid", 0, 1).unwrap().is_empty());
}
