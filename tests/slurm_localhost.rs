//! The README's Slurm recipe on a real Slurm (issue #16): `.ci/slurm_sweep.sh`
//! starts munged, slurmctld and slurmd on this machine, runs the job array
//! (one `montecarlo --shard K/4` per task) and the `aggregate` job that
//! depends on it (afterok), and checks that the aggregated summary equals a
//! single-machine sweep of the same 8 runs (wall-time fields masked). It
//! installs Debian's `slurm-wlm` and `munge` when missing and needs root, so
//! it is ignored in the default run (about 25 s once installed):
//! `cargo test --release --test slurm_localhost -- --ignored --nocapture`.

#[test]
#[ignore = "installs slurm-wlm and munge and starts daemons (needs root)"]
fn slurm_job_array_and_dependent_aggregate_equal_the_single_sweep() {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/.ci/slurm_sweep.sh");
    let o = std::process::Command::new("bash")
        .arg(script)
        .env("TESTBED_BIN", env!("CARGO_BIN_EXE_testbed"))
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    println!("{out}{}", String::from_utf8_lossy(&o.stderr));
    assert!(o.status.success(), "slurm_sweep.sh failed");
    assert!(out.contains("equals the single-machine sweep"), "{out}");
}
