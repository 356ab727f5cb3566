//! Why: the flight core is flown on vehicles it was not tuned on — other autopilots' inner loops,
//! other people's simulators — and a loop that is stable on one inner loop can oscillate on
//! another (a body rate that steps with the command once ran straight into the velocity control
//! sees, a bearing rate predicted with the instantaneous gyro another).
//!
//! What: the closed loop of the actual code (estimator, guidance, control and the simulated
//! vehicle), linearised by finite differences around a hover and broken at the autopilot's input
//! one command channel at a time (`models/world/src/margins.rs`), at paper and full scale, on
//! each inner-loop variant: the rate loop, a first-order attitude lag with no rate loop from
//! τ = 0.04 to 0.25 s, and a 20 ms pure command delay. Claim: gain margin ≥ 6 dB both ways, phase
//! margin ≥ 45°, delay margin ≥ 20 ms (beyond the delay the variant already has).

mod common;
use common::*;
use deckland_world::margins::{Channel, LoopMargins, MarginError, default_amplitude, loop_margins};
use deckland_world::scenario::Scenario;
use deckland_world::vehicle::InnerLoop;
use rayon::prelude::*;

fn check(scale: &str) {
    let base = scenario(scale);
    // Vibration is noise, which the linearisation leaves out.
    let cases: Vec<(String, Scenario, Channel)> = vehicle_variants(&base)
        .into_iter()
        .filter(|(_, sc)| sc.vehicle.gyro_vibration == 0.0)
        .flat_map(|(name, sc)| Channel::ALL.map(|c| (name.clone(), sc.clone(), c)))
        .collect();
    let results: Vec<(String, LoopMargins)> = cases
        .into_par_iter()
        .map(|(name, sc, c)| {
            let m = loop_margins(&sc, c, default_amplitude(&sc, c))
                .unwrap_or_else(|e| panic!("{scale}, {name}, {}: {e}", c.name()));
            (name, m)
        })
        .collect();
    let mut failed = Vec::new();
    for (name, m) in &results {
        let line = format!(
            "{scale}, {name}, {}: crossover {:.2} rad/s, GM {:.1} dB (lower {:.1} dB), PM {:.1}°, \
             DM {:.0} ms",
            m.channel.name(),
            m.crossover_rad_s,
            m.gain_margin_db,
            m.lower_gain_margin_db,
            m.phase_margin_deg,
            1e3 * m.delay_margin_s
        );
        println!("{line}");
        if !(m.gain_margin_db >= 6.0
            && m.lower_gain_margin_db >= 6.0
            && m.phase_margin_deg >= 45.0
            && m.delay_margin_s >= 0.02)
        {
            failed.push(line);
        }
    }
    assert!(failed.is_empty(), "margins short:\n{}", failed.join("\n"));
}

#[test]
fn paper_scale_margins_on_every_inner_loop() {
    check("paper-moving");
}

#[test]
fn full_scale_margins_on_every_inner_loop() {
    check("full-scale-ss4");
}

/// The measurement finds an instability: a loop gain raised far beyond the margin (the springs
/// and dampers ten times the paper's, against the slowest attitude lag and a 20 ms delay) shows
/// as a negative margin or as a flight that cannot hold, never as a healthy loop.
#[test]
fn an_unstable_loop_is_not_reported_healthy() {
    let mut sc = scenario("paper-moving");
    sc.vehicle.inner_loop = InnerLoop::AttitudeLag;
    sc.vehicle.tau_attitude = 0.25;
    sc.vehicle.command_delay_s = 0.02;
    sc.control.k = [40.0; 3];
    sc.control.b = [20.0; 3];
    match loop_margins(&sc, Channel::Roll, default_amplitude(&sc, Channel::Roll)) {
        Ok(m) => assert!(
            m.phase_margin_deg < 10.0 || m.gain_margin_db < 3.0,
            "PM {:.1}°, GM {:.1} dB",
            m.phase_margin_deg,
            m.gain_margin_db
        ),
        Err(e @ MarginError::NotClosed { .. }) => println!("the loop could not hold: {e}"),
        Err(e) => panic!("{e}"),
    }
}
