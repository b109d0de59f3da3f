mod core_support;

#[test]
fn y_tree_builds_and_answers() {
    let t = core_support::y_tree();
    assert_eq!(t.branches().len(), 4);
    let h = t.nearest(&nalgebra::Point3::new(-25.0, 1.0, 60.0));
    assert_eq!(t.branch(h.segment.branch).name, "right");
}
