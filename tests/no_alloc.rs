//! No heap allocation in a filter, guidance or control step: a counting global allocator watches
//! FlightCore being stepped (IMU samples, frames, ticks) mid-approach.

mod common;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;
static ALLOCS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The counter is global: one test at a time.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Flies `sc` to `warm_up` s, then steps a copy of its flight core alone on the next second of
/// the world's sensor data and returns the heap allocations of those 200 steps.
fn allocations_in_flight_core_steps(sc: &deckland_world::scenario::Scenario, warm_up: f64) -> u64 {
    use deckland_flight::camera::BearingTracker;
    use deckland_flight::deck_prediction::HEAVE;
    use deckland_flight::types::{AutopilotStatus, BaroSample};
    use deckland_world::runner::{Lockstep, RunOptions};
    let mut ls = Lockstep::new(
        sc,
        RunOptions {
            seed: 2,
            record: false,
            keep_commands: false,
        },
    )
    .unwrap();
    ls.advance(warm_up);
    // Gather one second of the world's sensor data first (the world may allocate), then feed it
    // to the flight core alone.
    let mut imu = Vec::new();
    let mut heights = Vec::new();
    let mut frames = Vec::new();
    let intr = sc.intrinsics();
    let mut tracker = BearingTracker::new(sc.sim.tracker_gate, 0.1);
    let mut core = ls.core.clone();
    let t0 = ls.time();
    for k in 0..200 {
        let t = t0 + 0.005 * (k + 1) as f64;
        let vs = *ls.sim.world.airframe.vehicle.state();
        heights.push(-vs.position.z);
        let a = &mut ls.sim.world.airframe;
        imu.push(a.imu.sample(t, &vs, &a.vehicle.acceleration()));
        if k % 7 == 0 {
            let deck = ls.sim.world.deck_state(t);
            let px =
                ls.sim
                    .world
                    .camera
                    .capture(t - 0.03, k as u64, &vs, &deck, &ls.sim.world.markers);
            frames.push(tracker.process(&intr, &px));
        }
    }
    let before = ALLOCS.load(Ordering::Relaxed);
    let mut fi = 0;
    let mut commands = 0u32;
    for (k, s) in imu.iter().enumerate() {
        core.on_imu(s).unwrap();
        // The autopilot's status each sample, a barometer sample every eighth (25 Hz).
        core.on_autopilot(&AutopilotStatus {
            t: s.t,
            landed: false,
            baro: (k % 8 == 0).then_some(BaroSample {
                t: s.t,
                altitude: heights[k],
            }),
        });
        while fi < frames.len() && frames[fi].t_capture + 0.03 <= s.t {
            core.on_frame(&frames[fi]);
            fi += 1;
        }
        let tick = core.tick(s.t);
        commands += u32::from(tick.command.thrust > 0.0);
        if let Some(p) = core.guidance.predictor.as_ref() {
            std::hint::black_box(p.forecast(HEAVE, s.t, 3.0));
        }
    }
    let after = ALLOCS.load(Ordering::Relaxed);
    assert!(
        fi > 20 && commands > 100,
        "frames {fi}, commands {commands}"
    );
    assert!(core.estimator.stats().frames_fused > 20);
    if let Some(p) = core.guidance.predictor.as_ref() {
        assert!(p.ready() && p.stats.fits > 20, "{:?}", p.stats);
        assert!(p.stats.altitudes >= 20, "{:?}", p.stats);
    }
    after - before
}

#[test]
fn flight_core_steps_do_not_allocate() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let sc = common::scenario("paper-moving");
    assert_eq!(
        allocations_in_flight_core_steps(&sc, 5.0),
        0,
        "heap allocations in 200 flight-core steps"
    );
}

/// With the commit decision configured, guidance also samples, refits and tabulates the
/// deck-motion forecast every 0.1 s, and its height filter takes the barometer: still no
/// allocation.
#[test]
fn flight_core_steps_with_the_deck_forecast_do_not_allocate() {
    use deckland_flight::deck_prediction::PredictionConfig;
    use deckland_flight::phases::CommitConfig;
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut sc = common::scenario("paper-moving");
    sc.phases.commit = Some(CommitConfig {
        height: 0.5,
        descent_s: 3.0,
        contact_s: Some(3.0),
        window_s: 0.5,
        max_heave_rate: 0.2,
        max_tilt_deg: 8.0,
        confidence: 0.99,
        max_wait_s: 20.0,
        prediction: PredictionConfig {
            sample_hz: 10.0,
            window_s: 20.0,
            min_history_s: 4.0,
            order: 8,
            observation_noise: [0.01, 0.002, 0.002],
            integrated: [true, false, false],
            baro_time_constant_s: Some(3.0),
            trend_degree: [2; 3],
        },
    });
    assert_eq!(
        allocations_in_flight_core_steps(&sc, 8.0),
        0,
        "heap allocations in 200 flight-core steps with the deck forecast"
    );
}
