//! Lights in the scene that are not the landing lights, and landing lights that fail: what both
//! simulated cameras (geometric and rendered) see besides the deck's markers.
//!
//! - **Reflections** of each deck light in the water: the light mirrored about a level water
//!   surface `water_below_deck` below the deck origin, dimmer (`gain`), shimmering (its point on
//!   the water displaced by `shimmer_m` each frame, and present with probability `presence`).
//! - **Ship lights**: fixed lights in deck axes off the landing area (navigation lights, flood
//!   lights on the superstructure); they move with the deck and persist from frame to frame.
//! - **Flicker**: each deck light is off in a frame with probability `flicker_prob` (a light
//!   failed for the whole flight is an `occlusion` fault from 0 s, `models/src/world/faults.rs`).
//!
//! Uniform spurious lights (`camera.spurious_per_frame`) and sun glints (`render.glint_specks`)
//! are the cameras' own.

use arrayvec::ArrayVec;
use nalgebra::Vector3;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use serde::{Deserialize, Serialize};

use super::deck::{ConfigError, DeckState, check, check_non_negative, check_positive};
use crate::flight::types::MAX_DETECTIONS;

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

/// A light the cameras project: a point in deck axes (a reflection's is below the deck) and its
/// brightness relative to a deck light.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SceneLight {
    pub b_d: Vector3<f64>,
    pub gain: f64,
}

/// The lights of one frame: the visible markers (less the flickering ones), their reflections
/// and the ship's lights. Deterministic for the generator's state.
pub fn scene_lights(
    cfg: &ClutterConfig,
    deck: &DeckState,
    markers: &[Vector3<f64>],
    rng: &mut ChaCha8Rng,
) -> ArrayVec<SceneLight, MAX_DETECTIONS> {
    let mut out = ArrayVec::new();
    let mut lit = ArrayVec::<Vector3<f64>, MAX_DETECTIONS>::new();
    for b in markers {
        if cfg.flicker_prob > 0.0 && rng.random_bool(cfg.flicker_prob) {
            continue;
        }
        if lit.try_push(*b).is_err() {
            break;
        }
    }
    for b in &lit {
        let _ = out.try_push(SceneLight { b_d: *b, gain: 1.0 });
    }
    for l in &cfg.ship_lights {
        let _ = out.try_push(SceneLight {
            b_d: Vector3::from(*l),
            gain: 1.0,
        });
    }
    if let Some(r) = &cfg.reflections {
        // The water is level, `water_below_deck` below the deck origin (NED z down).
        let z_w = deck.position.z + r.water_below_deck;
        let shimmer = (r.shimmer_m > 0.0)
            .then(|| Normal::new(0.0, r.shimmer_m).ok())
            .flatten();
        for b in &lit {
            if r.presence < 1.0 && !rng.random_bool(r.presence) {
                continue;
            }
            let p = deck.point_position(b);
            let mut m = Vector3::new(p.x, p.y, 2.0 * z_w - p.z);
            if let Some(n) = &shimmer {
                m.x += n.sample(rng);
                m.y += n.sample(rng);
            }
            let b_d = deck.r_id.tr_mul(&(m - deck.position));
            if out.try_push(SceneLight { b_d, gain: r.gain }).is_err() {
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
            r_id: crate::flight::frames::euler_to_r(0.0, 0.0, 0.7),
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
        assert_eq!(l.len(), 5);
        for (k, b) in markers.iter().enumerate() {
            let p = deck.point_position(b);
            let m = deck.point_position(&l[3 + k].b_d);
            assert!((m.xy() - p.xy()).norm() < 1e-12);
            assert!(((m.z + p.z) / 2.0 - (deck.position.z + 1.0)).abs() < 1e-12);
            assert_eq!(l[3 + k].gain, 0.3);
        }
        cfg.flicker_prob = 0.5;
        if let Some(r) = cfg.reflections.as_mut() {
            r.presence = 0.5;
        }
        let n: usize = (0..2000)
            .map(|_| scene_lights(&cfg, &deck, &markers, &mut rng).len())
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
