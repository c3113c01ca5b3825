//! Bad scenario files: a one-line error naming the file and the field or line,
//! exit code 2, no panic, and nothing written to `--out`.

mod common;

use std::process::Command;

const QUICK: &str = include_str!("../scenarios/quick_loop.toml");

fn testbed(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(args)
        .output()
        .expect("the testbed binary runs");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Writes `text` as a scenario, runs `testbed run` on it, and checks the failure.
fn expect_rejected(name: &str, text: &str, must_mention: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    let out = dir.path().join("out");
    let (code, stderr) = testbed(&[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{name}: exit code {code}, stderr: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(
        lines.len(),
        1,
        "{name}: expected a one-line error, got: {stderr}"
    );
    assert!(
        lines[0].contains(&format!("{name}.toml")),
        "{name}: error does not name the file: {stderr}"
    );
    for m in must_mention {
        assert!(
            lines[0].contains(m),
            "{name}: error does not mention `{m}`: {stderr}"
        );
    }
    assert!(!stderr.contains("panicked"), "{name}: panicked: {stderr}");
    assert!(!out.exists(), "{name}: something was written to --out");
}

/// Replaces the first line starting with `key =` inside `[table]` by `new_line`.
fn with_line(table: &str, key: &str, new_line: &str) -> String {
    let mut in_table = false;
    let mut done = false;
    let mut out = String::new();
    for line in QUICK.lines() {
        let t = line.trim();
        // A table header (not an array value such as a waypoint line `[2.6, ...`).
        if t.starts_with('[')
            && t.chars()
                .nth(1)
                .is_some_and(|c| c.is_ascii_alphabetic() || c == '[')
        {
            in_table = t == format!("[{table}]") || t == format!("[[{table}]]");
        }
        if in_table
            && !done
            && (t.starts_with(&format!("{key} ")) || t.starts_with(&format!("{key}=")))
        {
            out.push_str(new_line);
            done = true;
        } else {
            out.push_str(line);
        }
        out.push('\n');
    }
    assert!(done, "quick_loop.toml has no `{key}` in [{table}]");
    out
}

#[test]
fn builtin_and_shipped_scenarios_are_valid() {
    testbed::scenario::Scenario::builtin();
    for name in ["quick_loop", "vicon_loops", "spencer_multifloor"] {
        let s = common::scenario(name);
        assert_eq!(s.name, name);
    }
}

#[test]
fn unknown_field_is_named_with_its_line() {
    let text = QUICK.replacen("[trajectory]", "[trajectory]\nlapz = 3", 1);
    let line = text.lines().position(|l| l.starts_with("lapz")).unwrap() + 1;
    expect_rejected("unknown_field", &text, &["lapz", &format!(":{line}:")]);
}

#[test]
fn wrong_type_is_named() {
    let text = with_line("trajectory", "laps", "laps = \"three\"");
    expect_rejected("wrong_type", &text, &["laps"]);
}

#[test]
fn zero_and_negative_rates_are_named() {
    expect_rejected(
        "zero_rate",
        &with_line("imu", "rate_hz", "rate_hz = 0.0"),
        &["imu.rate_hz"],
    );
    expect_rejected(
        "negative_rate",
        &with_line("cameras", "rate_hz", "rate_hz = -20.0"),
        &["rate_hz"],
    );
}

#[test]
fn zero_laps_is_named() {
    expect_rejected(
        "zero_laps",
        &with_line("trajectory", "laps", "laps = 0"),
        &["trajectory.laps"],
    );
}

#[test]
fn empty_waypoints_are_named() {
    let start = QUICK.find("waypoints = [").unwrap();
    let end = start + QUICK[start..].find("\n]\n").unwrap() + 3;
    let text = format!("{}waypoints = []\n{}", &QUICK[..start], &QUICK[end..]);
    expect_rejected("empty_waypoints", &text, &["trajectory.waypoints"]);
}

#[test]
fn non_finite_number_is_named() {
    expect_rejected(
        "non_finite",
        &with_line("trajectory", "speed_mps", "speed_mps = nan"),
        &["trajectory.speed_mps"],
    );
}

#[test]
fn unreadable_path_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("does_not_exist.toml");
    let out = dir.path().join("out");
    let (code, stderr) = testbed(&[
        "run",
        missing.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("does_not_exist.toml"), "{stderr}");
    assert_eq!(
        stderr.lines().filter(|l| !l.trim().is_empty()).count(),
        1,
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn waypoint_inside_a_box_is_named() {
    // Put the first waypoint at the centre of an explicit box added to the world.
    let scenario = testbed::scenario::Scenario::builtin();
    let w = scenario.trajectory.waypoints[0];
    let text = format!(
        "{QUICK}\n[[world.shapes]]\nkind = \"cuboid\"\nhalf_extents_m = [0.3, 0.3, 0.3]\nposition_m = [{}, {}, {}]\n",
        w[0], w[1], w[2]
    );
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("waypoint_in_box.toml");
    std::fs::write(&path, &text).unwrap();
    let out = dir.path().join("out");
    let (code, stderr) = testbed(&[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(stderr.contains("waypoint"), "{stderr}");
    assert!(stderr.contains("waypoint_in_box.toml"), "{stderr}");
    assert!(!out.exists());
}
