//! End-to-end tests of `mavdock spline` and the Level 1 part of `mavdock plan`.

mod cli_common;

use cli_common::{TempDir, mavdock};

#[test]
fn spline_paper_case_writes_json_and_svg() {
    let dir = TempDir::new("paper");
    let (json, svg) = (dir.join("paper.json"), dir.join("paper.svg"));
    let out = mavdock()
        .args([
            "spline",
            "--waypoints=-5,-4,-4,-3,-2,-2,-1,0",
            "--tau",
            "100",
            "--x0",
            "-5",
            "--v0",
            "0",
            "--epsilon",
            "0",
            "--end",
            "dock",
            "--json",
        ])
        .arg(&json)
        .arg("--svg")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // The continuous optimum, computed independently in the unit tests
    // (closed-form transfer energies minimised over the knot states).
    let objective = doc["objective"].as_f64().unwrap();
    assert!(
        (objective - 14.723967987).abs() / 14.723967987 < 1e-6,
        "{objective}"
    );
    let knots = doc["knots"].as_array().unwrap();
    assert_eq!(knots.len(), 8);
    assert_eq!(knots[0]["x"].as_f64(), Some(-5.0));
    assert_eq!(knots[7]["x"].as_f64(), Some(0.0));
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(
        text.starts_with("<svg") && text.contains("polyline"),
        "not an SVG plot"
    );
}

#[test]
fn spline_rejects_bad_input_with_exit_code_2() {
    let out = mavdock()
        .args(["spline", "--waypoints=-2,-1,0", "--epsilon", "0.7"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("epsilon"));
}

#[test]
fn plan_json_carries_level1_fields_and_certified_separation() {
    let dir = TempDir::new("plan");
    let (json, svg) = (dir.join("plan.json"), dir.join("plan.svg"));
    let out = mavdock()
        .arg("plan")
        .arg("--json")
        .arg(&json)
        .arg("--svg")
        .arg(&svg)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let doc: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let sep = &doc["separation"];
    let d = sep["min_separation_cells"].as_f64().unwrap();
    assert!(d >= sep["required_cells"].as_f64().unwrap(), "{sep}");
    for v in doc["vehicles"].as_array().unwrap() {
        assert!(v["objective"].as_f64().unwrap() > 0.0);
        assert!(v["max_speed_mps"].as_f64().unwrap() > 0.0);
        let pieces = v["pieces"].as_array().unwrap();
        let last = pieces.last().unwrap();
        assert_eq!(last["t1"].as_f64(), v["dock_step"].as_f64());
        assert_eq!(last["p1"], serde_json::json!([0.0, 0.0]));
    }
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));
}
