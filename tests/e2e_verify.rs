//! `mavdock demo` then `mavdock verify` on the SITL's ground truth: the
//! flight passes P0; a truth file doctored to put two vehicles too close
//! fails with exit 4, naming the pair.

use std::process::Command;

fn mavdock() -> Command {
    Command::new(env!("CARGO_BIN_EXE_mavdock"))
}

#[test]
fn demo_outputs_verify_and_a_doctored_truth_is_caught() {
    let dir = std::env::temp_dir().join(format!("mavdock-e2e-verify-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = mavdock()
        .args(["demo", "--quiet", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("sysid"), "{stdout}");
    for f in ["report.json", "flight.tlog", "flight.svg", "truth.csv"] {
        assert!(dir.join(f).is_file(), "{f} written");
    }
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap();
    for k in [
        "config",
        "plan",
        "vehicles",
        "min_separation_m",
        "violations",
    ] {
        assert!(report.get(k).is_some(), "report has {k}");
    }

    let verify = |truth: &std::path::Path| {
        mavdock()
            .args(["verify", "--report"])
            .arg(dir.join("report.json"))
            .arg("--truth")
            .arg(truth)
            .output()
            .unwrap()
    };
    let ok = verify(&dir.join("truth.csv"));
    assert_eq!(
        ok.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&ok.stdout)
    );

    // Doctor: vehicle 16 (starts at (3, 3), 42 m out) is moved onto vehicle
    // 8's true position (3, 1) at every instant both are in the record.
    let csv = std::fs::read_to_string(dir.join("truth.csv")).unwrap();
    let mut of8 = std::collections::HashMap::new();
    for l in csv.lines().skip(1) {
        let f: Vec<&str> = l.split(',').collect();
        if f[1] == "8" {
            of8.insert(f[0].to_string(), (f[2].to_string(), f[3].to_string()));
        }
    }
    let doctored: Vec<String> = csv
        .lines()
        .map(|l| {
            let mut f: Vec<String> = l.split(',').map(str::to_string).collect();
            if f.get(1).map(String::as_str) == Some("16")
                && let Some((e, n)) = of8.get(&f[0])
            {
                f[2] = format!("{}", e.parse::<f64>().unwrap() + 0.5);
                f[3] = n.clone();
            }
            f.join(",")
        })
        .collect();
    let bad = dir.join("doctored.csv");
    std::fs::write(&bad, doctored.join("\n")).unwrap();
    let caught = verify(&bad);
    let text = String::from_utf8_lossy(&caught.stdout);
    assert_eq!(caught.status.code(), Some(4), "{text}");
    assert!(text.contains("vehicles 8 and 16"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
