//! Value-space fuzz of scenario files (issue #18): every numeric field of the
//! built-in scenario (`quick_loop`, with every default written out, arrays
//! element by element) gets extreme values. Loading must either fail with one
//! line naming the file and the field, or succeed with a size estimate inside
//! the default limits; a small random sample of the accepted cases is also
//! simulated (only tiny ones) and must not panic or exceed its estimate.

use std::panic::{AssertUnwindSafe, catch_unwind};

use proptest::prelude::*;
use testbed::scenario::{Scenario, SizeEstimate, SizeLimits};
use toml::Value;

/// One step of a path into the TOML tree.
#[derive(Clone, Debug)]
enum Seg {
    Key(String),
    Index(usize),
}

/// The base document: the built-in scenario with every default written out.
fn base() -> Value {
    Value::try_from(Scenario::builtin()).expect("the scenario serializes")
}

fn numeric_paths(v: &Value, path: &mut Vec<Seg>, out: &mut Vec<Vec<Seg>>) {
    match v {
        Value::Integer(_) | Value::Float(_) => out.push(path.clone()),
        Value::Table(t) => {
            for (k, x) in t {
                path.push(Seg::Key(k.clone()));
                numeric_paths(x, path, out);
                path.pop();
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                path.push(Seg::Index(i));
                numeric_paths(x, path, out);
                path.pop();
            }
        }
        _ => {}
    }
}

fn dotted(path: &[Seg]) -> String {
    let mut s = String::new();
    for p in path {
        match p {
            Seg::Key(k) if s.is_empty() => s.push_str(k),
            Seg::Key(k) => {
                s.push('.');
                s.push_str(k);
            }
            Seg::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    s
}

fn last_key(path: &[Seg]) -> &str {
    path.iter()
        .rev()
        .find_map(|p| match p {
            Seg::Key(k) => Some(k.as_str()),
            Seg::Index(_) => None,
        })
        .unwrap_or("")
}

fn set(v: &mut Value, path: &[Seg], x: Value) {
    let slot = path.iter().fold(v, |v, p| match p {
        Seg::Key(k) => v.get_mut(k.as_str()).expect("path exists"),
        Seg::Index(i) => v.get_mut(*i).expect("path exists"),
    });
    *slot = x;
}

/// The extreme values tried for every field; u64::MAX is written as a float
/// (TOML integers are i64).
fn extremes() -> Vec<Value> {
    vec![
        Value::Integer(0),
        Value::Integer(-1),
        Value::Float(0.0),
        Value::Float(-1.0),
        Value::Float(f64::NAN),
        Value::Float(f64::INFINITY),
        Value::Float(f64::NEG_INFINITY),
        Value::Float(1e12),
        Value::Integer(4_294_967_295),
        Value::Integer(i64::MAX),
        Value::Float(18_446_744_073_709_551_615.0),
    ]
}

/// What one case gave.
enum Outcome {
    /// Rejected with a one-line error naming the field.
    Error,
    /// Accepted, with its estimate.
    Ok(Box<(Scenario, SizeEstimate)>),
    /// Something that must not happen.
    Bad(String),
}

fn load(path: &[Seg], x: &Value) -> Outcome {
    let mut doc = base();
    set(&mut doc, path, x.clone());
    let text = match toml::to_string(&doc) {
        Ok(t) => t,
        Err(e) => return Outcome::Bad(format!("cannot write the case: {e}")),
    };
    let limits = SizeLimits::default();
    let r = catch_unwind(|| Scenario::from_toml_str_with_limits(&text, "fuzz.toml", &limits));
    let field = dotted(path);
    match r {
        Err(_) => Outcome::Bad(format!("{field} = {x}: panicked")),
        Ok(Err(e)) => {
            let msg = e.to_string();
            let names = msg.contains(&field)
                || msg.contains(last_key(path))
                || related(&field).iter().any(|f| msg.contains(f));
            if msg.lines().count() != 1 || !msg.starts_with("fuzz.toml") || !names {
                Outcome::Bad(format!("{field} = {x}: {msg}"))
            } else {
                Outcome::Error
            }
        }
        Ok(Ok(s)) => match s.check_size(&limits) {
            Ok(est) => Outcome::Ok(Box::new((s, est))),
            Err(e) => Outcome::Bad(format!("{field} = {x}: loaded but {e}")),
        },
    }
}

/// Fields whose error names their partner (a minimum and its maximum, a rate
/// that must divide another) rather than themselves.
fn related(field: &str) -> Vec<&'static str> {
    match field {
        "estimator.triangulation.min_depth_m" => vec!["triangulation.max_depth_m"],
        "cameras[0].min_depth_m" => vec!["cameras[0].max_range_m"],
        "imu.rate_hz" => vec!["cameras[0].rate_hz", "shake_frequency_hz"],
        "world.clutter_size_m[0]" => vec!["world.clutter_size_m"],
        _ => vec![],
    }
}

/// Builds the simulation of a small accepted case and checks it against its
/// estimate.
fn smoke(s: &Scenario, est: &SizeEstimate) -> Result<(), String> {
    if est.duration_s > 120.0 || est.landmarks > 1e4 || est.world_objects > 100.0 {
        return Ok(());
    }
    let r = catch_unwind(AssertUnwindSafe(|| {
        let Ok(sim) = sim::Simulation::new(&s.sim_config()) else {
            return Ok(());
        };
        if sim.duration_s() > est.duration_s * (1.0 + 1e-9) + 1e-9 {
            return Err(format!(
                "{} s > estimate {} s",
                sim.duration_s(),
                est.duration_s
            ));
        }
        if sim.landmarks().len() as f64 > est.landmarks {
            return Err("more landmarks than estimated".into());
        }
        let imu = sim.imu_stream().samples.len() as f64;
        let frames = sim.camera_frames();
        let features: usize = frames.iter().map(|f| f.features.len()).sum();
        if imu > est.imu_samples
            || frames.len() as f64 > est.camera_frames
            || features as f64 > est.features
        {
            return Err(format!(
                "imu {imu}, frames {}, features {features} beyond {est:?}",
                frames.len()
            ));
        }
        Ok(())
    }));
    r.unwrap_or_else(|_| Err("the simulation panicked".into()))
}

#[test]
fn every_numeric_field_at_every_extreme_is_rejected_or_bounded() {
    let mut paths = Vec::new();
    numeric_paths(&base(), &mut Vec::new(), &mut paths);
    let (mut cases, mut errors, mut oks) = (0, 0, 0);
    let mut bad = Vec::new();
    for p in &paths {
        for x in extremes() {
            cases += 1;
            match load(p, &x) {
                Outcome::Error => errors += 1,
                Outcome::Ok(_) => oks += 1,
                Outcome::Bad(m) => bad.push(m),
            }
        }
    }
    println!(
        "value fuzz sweep: {} fields, {cases} scenarios, {errors} errors, {oks} oks, {} bad (panics or unnamed fields)",
        paths.len(),
        bad.len()
    );
    assert!(
        bad.is_empty(),
        "{} bad cases:\n{}",
        bad.len(),
        bad.join("\n")
    );
}

/// The paths of the base document, once.
fn all_paths() -> Vec<Vec<Seg>> {
    let mut paths = Vec::new();
    numeric_paths(&base(), &mut Vec::new(), &mut paths);
    paths
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 24,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    /// Two random fields at random extremes (or ordinary scalings); accepted
    /// small cases are simulated.
    #[test]
    fn random_pairs_are_rejected_or_simulate_within_their_estimate(
        a in any::<prop::sample::Index>(),
        b in any::<prop::sample::Index>(),
        xa in 0usize..11,
        scale in prop::sample::select(vec![0.5, 0.9, 1.1, 2.0]),
    ) {
        let paths = all_paths();
        let (pa, pb) = (&paths[a.index(paths.len())], &paths[b.index(paths.len())]);
        let mut doc = base();
        set(&mut doc, pa, extremes()[xa].clone());
        let slot = pb.iter().fold(&mut doc, |v, p| match p {
            Seg::Key(k) => v.get_mut(k.as_str()).unwrap(),
            Seg::Index(i) => v.get_mut(*i).unwrap(),
        });
        let scaled = match &*slot {
            Value::Float(f) => Value::Float(*f * scale),
            Value::Integer(i) => Value::Integer(((*i as f64) * scale).round() as i64),
            other => other.clone(),
        };
        *slot = scaled;
        let text = toml::to_string(&doc).unwrap();
        let limits = SizeLimits::default();
        let r = catch_unwind(|| Scenario::from_toml_str_with_limits(&text, "fuzz.toml", &limits));
        prop_assert!(r.is_ok(), "{} / {}: panicked", dotted(pa), dotted(pb));
        match r.unwrap() {
            Err(e) => {
                let msg = e.to_string();
                prop_assert_eq!(msg.lines().count(), 1, "{}", msg);
                prop_assert!(msg.starts_with("fuzz.toml"), "{}", msg);
            }
            Ok(s) => {
                let est = s.check_size(&limits).unwrap();
                let smoke = smoke(&s, &est);
                prop_assert!(smoke.is_ok(), "{} / {}: {:?}", dotted(pa), dotted(pb), smoke);
            }
        }
    }
}

#[test]
fn accepted_single_field_cases_simulate_within_their_estimate() {
    // Every 12th accepted case of the simulator's fields (the estimator's
    // settings do not reach the simulation), simulated when small.
    let paths = all_paths();
    let (mut accepted, mut simulated) = (0, 0);
    for p in &paths {
        if matches!(p.first(), Some(Seg::Key(k)) if k == "estimator" || k == "montecarlo") {
            continue;
        }
        for x in extremes() {
            if let Outcome::Ok(b) = load(p, &x) {
                accepted += 1;
                if accepted % 12 != 0 {
                    continue;
                }
                let (s, est) = *b;
                smoke(&s, &est).unwrap_or_else(|e| panic!("{} = {x}: {e}", dotted(p)));
                simulated += 1;
            }
        }
    }
    println!("value fuzz: {accepted} accepted simulator cases, {simulated} simulated, 0 panics");
}
