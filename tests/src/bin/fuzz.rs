//! The long fuzzing campaign (`scripts/fuzz.sh`): `fuzz [TARGET...] [--executions N] [--seed S]`
//! runs N executions of each target (ubx, rtcm, engine, blob, rinex; default all) from seed S, prints
//! executions, rate and findings per target, and writes each finding to
//! `tests/fuzz-regressions/<target>-<seed>-<k>.bin`, which `cargo test --test fuzz` replays.
//! Exit status 1 when anything was found.

use std::time::Instant;
use system_tests::fuzz::{campaign, regressions_folder, Corpus, Target};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let value = |flag: &str, default: u64| {
        args.iter()
            .position(|a| a == flag)
            .and_then(|i| args.get(i + 1))
            .map_or(default, |v| v.parse().unwrap_or_else(|_| panic!("{flag} needs a number, not {v}")))
    };
    let (executions, seed) = (value("--executions", 100_000), value("--seed", 1));
    let named: Vec<Target> = Target::ALL.into_iter().filter(|t| args.iter().any(|a| a == t.name())).collect();
    let targets = if named.is_empty() { Target::ALL.to_vec() } else { named };
    // Panics are findings, caught and kept: their default message would flood the output.
    std::panic::set_hook(Box::new(|_| {}));
    let corpus = Corpus::build();
    println!(
        "corpus: {} UBX, {} RTCM streams, {} engine stream pairs, a {}-byte blob, {} RINEX files",
        corpus.ubx.len(),
        corpus.rtcm.len(),
        corpus.engine.len(),
        corpus.blob.len(),
        corpus.rinex.len()
    );
    let mut found = 0;
    for target in targets {
        let start = Instant::now();
        let findings = campaign(target, &corpus, executions, seed, 20);
        let seconds = start.elapsed().as_secs_f64();
        println!("{:<7} {executions:>10} executions in {seconds:>8.1} s ({:>9.0}/s), {} findings", target.name(), executions as f64 / seconds, findings.len());
        for (k, f) in findings.iter().enumerate() {
            let path = regressions_folder().join(format!("{}-{seed}-{k}.bin", target.name()));
            std::fs::create_dir_all(regressions_folder()).expect("regressions folder");
            std::fs::write(&path, f.to_bytes()).expect("regression file");
            println!("  {}: {}", path.display(), f.what);
        }
        found += findings.len();
    }
    std::process::exit(i32::from(found > 0));
}
