//! The fuzzing harness in CI (`system_tests::fuzz`): a short campaign of every target finds
//! nothing, every kept regression input passes, and the harness itself catches what it must
//! (a mutation that keeps the checksum verifies; a changed blob byte is a finding when the
//! parser accepts it).

use system_tests::fuzz::{campaign, mutate, regressions_folder, Corpus, Finding, Framing, Rng, Target};

#[test]
fn a_short_campaign_of_every_target_finds_nothing() {
    let corpus = Corpus::build();
    for (target, executions) in [(Target::Ubx, 3_000), (Target::Rtcm, 3_000), (Target::Engine, 60), (Target::Blob, 200), (Target::Rinex, 2_000)] {
        let findings = campaign(target, &corpus, executions, 20_261_218, 3);
        let described: Vec<String> = findings.iter().map(|f| f.what.clone()).collect();
        assert!(findings.is_empty(), "{}: {described:?}", target.name());
    }
}

#[test]
fn every_kept_regression_input_passes() {
    let Ok(entries) = std::fs::read_dir(regressions_folder()) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        let f = Finding::from_file(&path).unwrap_or_else(|| panic!("{} is not a regression file", path.display()));
        assert_eq!(f.target.check(&f.input, &f.base, f.seed, None), Ok(()), "{}", path.display());
    }
}

#[test]
fn checksum_keeping_mutations_pass_the_framing() {
    let corpus = Corpus::build();
    let mut rng = Rng::new(7);
    let mut kept = 0;
    for _ in 0..200 {
        let input = &corpus.ubx[0];
        let out = mutate(input, input, Framing::Ubx, &mut rng);
        let mut frames = 0;
        let mut decoder = Box::new(shared_model::wire::ubx::FrameDecoder::<4096>::new());
        decoder.decode_all(&out, |_| frames += 1);
        let mut clean = 0;
        decoder.reset();
        decoder.decode_all(input, |_| clean += 1);
        // Only a checksum-keeping payload edit changes the bytes and keeps every frame.
        kept += usize::from(out.len() == input.len() && out != *input && frames == clean);
    }
    assert!(kept > 10, "{kept} of 200 mutations damaged a payload behind a valid checksum");
    // A blob that accepted a changed byte would be a finding.
    let mut blob = corpus.blob.clone();
    let last = blob.len() - 1;
    blob[last] ^= 1;
    assert!(Target::Blob.check(&blob, &[], 0, None).is_ok(), "the parser refuses it");
    assert!(Target::Blob.check(&corpus.blob, &[], 0, None).is_err(), "the unchanged blob is accepted, which the target reports");
}
