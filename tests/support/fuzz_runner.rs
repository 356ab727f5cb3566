//! The fuzz harnesses' runner (actors/tests/fuzz.rs, fmu/tests/fuzz.rs): `cases` cases from a
//! fixed seed, `DECKLAND_FUZZ_SEED` (default 0) choosing another, nothing persisted.

use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};

pub fn seeded_runner(cases: u32) -> TestRunner {
    let seed: u64 = std::env::var("DECKLAND_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let mut key = [0u8; 32];
    key[..8].copy_from_slice(&seed.to_le_bytes());
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            ..Config::default()
        },
        TestRng::from_seed(RngAlgorithm::ChaCha, &key),
    )
}
