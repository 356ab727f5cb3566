//! Lights in the scene that are not the landing lights, and landing lights that fail: what both
//! simulated cameras (geometric and rendered) see besides the deck's markers.
//!
//! - **Reflections** of each deck light in the water: the light mirrored about a level water
//!   surface `water_below_deck` below the deck origin, dimmer (`gain`), shimmering (its point on
//!   the water displaced by `shimmer_m` each frame, and present with probability `presence`).
//! - **Ship lights**: fixed lights in deck axes off the landing area (navigation lights, flood
//!   lights on the superstructure); they move with the deck and persist from frame to frame.
//! - **Flicker**: each deck light is off in a frame with probability `flicker_prob` (a light
//!   failed for the whole flight is an `occlusion` fault from 0 s, `models/world/src/faults/`).
//!
//! Uniform spurious lights (`camera.spurious_per_frame`) and sun glints (`render.glint_specks`)
//! are the cameras' own.

use arrayvec::ArrayVec;
use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::config_checks::{ConfigError, check, check_non_negative, check_positive};
use super::deck::DeckState;
use deckland_flight::types::MAX_DETECTIONS;

/// Reflections of the deck lights in the water.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReflectionConfig {
    /// Depth of the water surface below the deck origin, m (> 0).
    pub water_below_deck: f64,
    /// Brightness of a reflection relative to its light at the same range, in (0, 1].
    pub gain: f64,
    /// σ of the reflection's displacement on the water each frame, m.
    #[serde(default)]
    pub shimmer_m: f64,
    /// Probability a reflection is seen in a frame, in [0, 1].
    #[serde(default = "one")]
    pub presence: f64,
}

fn one() -> f64 {
    1.0
}

/// The scene's lights besides the markers (`[clutter]` in a scenario).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClutterConfig {
    #[serde(default)]
    pub reflections: Option<ReflectionConfig>,
    /// Fixed lights in deck axes, m.
    #[serde(default)]
    pub ship_lights: Vec<[f64; 3]>,
    /// Probability each deck light is off in a frame.
    #[serde(default)]
    pub flicker_prob: f64,
}

impl ClutterConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        check(
            (0.0..=1.0).contains(&self.flicker_prob),
            "clutter.flicker_prob",
            self.flicker_prob,
            "must be in [0, 1]",
        )?;
        for l in &self.ship_lights {
            for v in l {
                check(v.is_finite(), "clutter.ship_lights", *v, "must be finite")?;
            }
        }
        check(
            self.ship_lights.len() <= MAX_DETECTIONS / 2,
            "clutter.ship_lights",
            self.ship_lights.len() as f64,
            "at most 16 lights",
        )?;
        if let Some(r) = &self.reflections {
            check_positive("clutter.reflections.water_below_deck", r.water_below_deck)?;
            check(
                r.gain > 0.0 && r.gain <= 1.0,
                "clutter.reflections.gain",
                r.gain,
                "must be in (0, 1]",
            )?;
            check_non_negative(&[("clutter.reflections.shimmer_m", r.shimmer_m)])?;
            check(
                (0.0..=1.0).contains(&r.presence),
                "clutter.reflections.presence",
                r.presence,
                "must be in [0, 1]",
            )?;
        }
        Ok(())
    }

    pub fn is_empty(&self) -> bool {
        self.reflections.is_none() && self.ship_lights.is_empty() && self.flicker_prob == 0.0
    }
}

/// The lights of one frame the cameras project, index by index: points in deck axes (a
/// reflection's is below the deck) and each one's brightness relative to a deck light.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SceneLights {
    pub points: ArrayVec<Vector3<f64>, MAX_DETECTIONS>,
    pub gains: ArrayVec<f64, MAX_DETECTIONS>,
}

impl SceneLights {
    /// Adds a light; false (and nothing added) when full.
    fn push(&mut self, b_d: Vector3<f64>, gain: f64) -> bool {
        if self.points.is_full() {
            return false;
        }
        self.points.push(b_d);
        self.gains.push(gain);
        true
    }
}

/// The lights of one frame: the visible markers (less the flickering ones), the ship's lights and
/// the markers' reflections. Deterministic for the generator's state.
pub fn scene_lights(
    cfg: &ClutterConfig,
    deck: &DeckState,
    markers: &[Vector3<f64>],
    rng: &mut ChaCha8Rng,
) -> SceneLights {
    let mut out = SceneLights::default();
    for b in markers {
        if cfg.flicker_prob > 0.0 && rng.random_bool(cfg.flicker_prob) {
            continue;
        }
        if !out.push(*b, 1.0) {
            break;
        }
    }
    let lit = out.points.len();
    for l in &cfg.ship_lights {
        out.push(Vector3::from(*l), 1.0);
    }
    if let Some(r) = &cfg.reflections {
        // The water is level, `water_below_deck` below the deck origin (NED z down).
        let z_w = deck.position.z + r.water_below_deck;
        let shimmer = (r.shimmer_m > 0.0)
            .then(|| Normal::new(0.0, r.shimmer_m).ok())
            .flatten();
        for k in 0..lit {
            if r.presence < 1.0 && !rng.random_bool(r.presence) {
                continue;
            }
            let p = deck.point_position(&out.points[k]);
            let mut m = Vector3::new(p.x, p.y, 2.0 * z_w - p.z);
            if let Some(n) = &shimmer {
                m.x += n.sample(rng);
                m.y += n.sample(rng);
            }
            if !out.push(deck.r_id.tr_mul(&(m - deck.position)), r.gain) {
                break;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Why: a reflection must be where the water puts it, or the clutter tested is not the
    /// sea's. What: a level deck 1 m above the water: each light's reflection 2 m below it in
    /// NED, dimmed; flicker and presence take lights out at their rates.
    #[test]
    fn reflections_mirror_the_lights_about_the_water() {
        let deck = DeckState {
            t: 0.0,
            position: Vector3::new(3.0, -1.0, -2.0),
            velocity: Vector3::zeros(),
            acceleration: Vector3::zeros(),
            r_id: deckland_flight::frames::euler_to_r(0.0, 0.0, 0.7),
            omega: Vector3::zeros(),
            alpha: Vector3::zeros(),
        };
        let markers = [Vector3::new(0.5, 0.0, 0.0), Vector3::new(0.0, 0.3, -0.1)];
        let mut cfg = ClutterConfig {
            reflections: Some(ReflectionConfig {
                water_below_deck: 1.0,
                gain: 0.3,
                shimmer_m: 0.0,
                presence: 1.0,
            }),
            ship_lights: vec![[5.0, 2.0, -3.0]],
            flicker_prob: 0.0,
        };
        cfg.validate().unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let l = scene_lights(&cfg, &deck, &markers, &mut rng);
        assert_eq!((l.points.len(), l.gains.len()), (5, 5));
        for (k, b) in markers.iter().enumerate() {
            let p = deck.point_position(b);
            let m = deck.point_position(&l.points[3 + k]);
            assert!((m.xy() - p.xy()).norm() < 1e-12);
            assert!(((m.z + p.z) / 2.0 - (deck.position.z + 1.0)).abs() < 1e-12);
            assert_eq!(l.gains[3 + k], 0.3);
        }
        cfg.flicker_prob = 0.5;
        if let Some(r) = cfg.reflections.as_mut() {
            r.presence = 0.5;
        }
        let n: usize = (0..2000)
            .map(|_| scene_lights(&cfg, &deck, &markers, &mut rng).points.len())
            .sum();
        // 2 lights × 0.5 + 1 ship light + 2 × 0.5 × 0.5 reflections = 2.5 a frame.
        assert!(
            (n as f64 / 2000.0 - 2.5).abs() < 0.1,
            "{}",
            n as f64 / 2000.0
        );
        cfg.flicker_prob = 1.5;
        assert_eq!(cfg.validate().unwrap_err().field, "clutter.flicker_prob");
    }
}
