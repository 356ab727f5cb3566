//! Rendered camera images: 8-bit grayscale frames of the deck lights, for the image pipeline
//! (threshold, contours, moments, undistort) to run on in simulation.
//!
//! Each light is a 2-D Gaussian spot centred on its distorted pixel, as
//! [`GeometricCamera`] projects it ([`light_views`] reuses that projection). Pixel `(i, j)` covers
//! `[i − ½, i + ½] × [j − ½, j + ½]` (OpenCV's convention: integer coordinates are pixel
//! centres), and its value is the spot's mean over that square, computed exactly from the error
//! function, so the blob's centroid carries the sub-pixel position.
//!
//! Photometry, per light at range `ρ`:
//! - blob radius `r = f·light_radius_m/ρ` px on each axis (`f = fx`, `fy`), at least
//!   `min_blob_radius_px`; the spot's standard deviation is `σ = r/2`;
//! - peak `exposure · light_intensity / ρ²` DN, the peak of the continuous spot (a blob of a
//!   pixel or less has its brightest pixel below it, because the pixel averages the spot);
//! - motion blur: the spot is averaged along the segment the light sweeps during the exposure,
//!   centred on its pixel (the pixel is the mid-exposure position), which conserves its flux.
//!
//! A frame is: background, plus the horizon band, plus the lights, plus glint specks, plus
//! Gaussian sensor noise, clamped to `[0, 255]` and rounded. The distortion is applied to the
//! spot's centre only; its shape is not warped by the lens.

use arrayvec::ArrayVec;
use nalgebra::{Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Poisson, StandardNormal};
use serde::{Deserialize, Serialize};

use super::camera::GeometricCamera;
use super::config_checks::{ConfigError, check, check_non_negative, check_positive};
use super::deck::DeckState;
use super::vehicle::VehicleState;
use deckland_flight::camera::Intrinsics;
use deckland_flight::types::{MAX_DETECTIONS, PixelFrame};
pub use deckland_flight::vision::Image;

/// Spot sampling extends this many standard deviations (plus one pixel) from the centre; the
/// flux beyond it is below `e^−12.5 ≈ 4·10⁻⁶` of the peak.
const SPOT_EXTENT_SIGMAS: f64 = 5.0;
/// Most positions along a blur segment.
const MAX_BLUR_SAMPLES: usize = 512;

/// A bright band across the top rows of the image (the horizon and sky above it).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HorizonBand {
    /// Number of rows from the top of the image covered by the band.
    pub rows: u32,
    /// Brightness added to the background over the band, DN.
    pub brightness_dn: f64,
}

/// Photometry, sensor and clutter of the rendered camera.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RenderConfig {
    /// Radiant intensity of a light, as the peak of its spot at 1 m range with `exposure = 1`,
    /// DN·m²; the peak falls off as 1/range².
    pub light_intensity: f64,
    /// Exposure (integration time × gain), scaling every light's brightness; dimensionless.
    pub exposure: f64,
    /// Integration time of a frame, s: the lights' motion over it is the blur segment.
    pub exposure_s: f64,
    /// Physical radius of a light (its diffuser), m.
    pub light_radius_m: f64,
    /// Smallest blob radius, px (the optics' blur spot): far lights do not shrink below it.
    pub min_blob_radius_px: f64,
    /// Background level, DN.
    pub background_dn: f64,
    /// Standard deviation of the Gaussian sensor noise added to every pixel, DN.
    pub noise_sigma_dn: f64,
    /// Motion blur: `None` renders none; `Some(l)` smears each light along its image-plane
    /// motion during the exposure ([`LightView::velocity_px`]), over at most `l` px.
    pub motion_blur_px: Option<f64>,
    /// Mean number of glint specks per frame (Poisson), uniform over the image.
    pub glint_specks: f64,
    /// Peak brightness of a glint speck above the background, DN.
    pub glint_brightness_dn: f64,
    /// Standard deviation of a glint speck's spot, px.
    pub glint_sigma_px: f64,
    /// Bright band at the top of the image when the camera sees the horizon; `None` for none.
    pub horizon_band: Option<HorizonBand>,
}

impl Default for RenderConfig {
    fn default() -> Self {
        RenderConfig {
            // 150 DN peak at 5 m.
            light_intensity: 3750.0,
            exposure: 1.0,
            exposure_s: 0.005,
            light_radius_m: 0.01,
            min_blob_radius_px: 0.8,
            background_dn: 8.0,
            noise_sigma_dn: 2.0,
            motion_blur_px: None,
            glint_specks: 0.0,
            glint_brightness_dn: 200.0,
            glint_sigma_px: 0.5,
            horizon_band: None,
        }
    }
}

impl RenderConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_non_negative(&[
            ("render.light_intensity", self.light_intensity),
            ("render.exposure", self.exposure),
            ("render.exposure_s", self.exposure_s),
            ("render.light_radius_m", self.light_radius_m),
            ("render.background_dn", self.background_dn),
            ("render.noise_sigma_dn", self.noise_sigma_dn),
            ("render.glint_specks", self.glint_specks),
            ("render.glint_brightness_dn", self.glint_brightness_dn),
        ])?;
        check_positive("render.min_blob_radius_px", self.min_blob_radius_px)?;
        check_positive("render.glint_sigma_px", self.glint_sigma_px)?;
        if let Some(l) = self.motion_blur_px {
            check(
                l >= 0.0 && !l.is_nan(),
                "render.motion_blur_px",
                l,
                "must be non-negative",
            )?;
        }
        if let Some(band) = &self.horizon_band {
            check(
                band.brightness_dn.is_finite(),
                "render.horizon_band.brightness_dn",
                band.brightness_dn,
                "must be finite",
            )?;
        }
        Ok(())
    }
}

/// One light as the camera sees it during an exposure.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LightView {
    /// Distorted pixel of the light's centre at mid-exposure, as [`GeometricCamera`] projects
    /// it, px.
    pub pixel: [f64; 2],
    /// Distance from the camera, m.
    pub range_m: f64,
    /// Motion of the pixel over the exposure, px per exposure (the blur segment).
    pub velocity_px: [f64; 2],
    /// Brightness relative to a deck light at the same range (a reflection's is below 1).
    pub gain: f64,
}

/// Renders frames of the deck lights; the config is assumed valid ([`RenderConfig::validate`]).
/// Deterministic for a seed: the same seed and the same inputs give the same frames.
#[derive(Clone, Debug)]
pub struct Renderer {
    cfg: RenderConfig,
    intr: Intrinsics,
    rng: ChaCha8Rng,
    /// The frame in linear DN, before noise and quantisation.
    acc: Vec<f32>,
    /// Per-axis pixel weights of the spot being drawn (at most a row and a column).
    wx: Vec<f64>,
    wy: Vec<f64>,
    image: Image,
    rejected_lights: u64,
    last_glints: usize,
}

impl Renderer {
    pub fn new(cfg: RenderConfig, intrinsics: Intrinsics, seed: u64) -> Self {
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        Renderer {
            cfg,
            intr: intrinsics,
            rng: ChaCha8Rng::seed_from_u64(seed),
            acc: vec![0.0; w * h],
            wx: Vec::with_capacity(w + 1),
            wy: Vec::with_capacity(h + 1),
            image: Image {
                width: intrinsics.width,
                height: intrinsics.height,
                data: vec![0; w * h],
            },
            rejected_lights: 0,
            last_glints: 0,
        }
    }

    pub fn config(&self) -> &RenderConfig {
        &self.cfg
    }

    pub fn intrinsics(&self) -> &Intrinsics {
        &self.intr
    }

    /// The last frame rendered by [`Renderer::render`].
    pub fn image(&self) -> &Image {
        &self.image
    }

    /// Lights skipped because their pixel, range or velocity was not finite or the range was not
    /// positive.
    pub fn rejected_lights(&self) -> u64 {
        self.rejected_lights
    }

    /// Glint specks drawn in the last frame.
    pub fn last_glints(&self) -> usize {
        self.last_glints
    }

    /// Blob radius `[x, y]` of a light at `range_m`, px.
    pub fn blob_radius_px(&self, range_m: f64) -> [f64; 2] {
        let r = self.cfg.light_radius_m / range_m;
        let min = self.cfg.min_blob_radius_px;
        [(self.intr.fx * r).max(min), (self.intr.fy * r).max(min)]
    }

    /// Peak of a light's (unblurred) spot at `range_m`, DN above the background.
    pub fn peak_dn(&self, range_m: f64) -> f64 {
        self.cfg.exposure * self.cfg.light_intensity / (range_m * range_m)
    }

    /// Renders one frame into the renderer's own buffer, reused from frame to frame.
    pub fn render(&mut self, lights: &[LightView]) -> &Image {
        let mut image = std::mem::take(&mut self.image);
        self.render_into(lights, &mut image);
        self.image = image;
        &self.image
    }

    /// Renders one frame into `out`, resized to the camera's image when it is not already (so a
    /// caller can keep its own pool of buffers).
    pub fn render_into(&mut self, lights: &[LightView], out: &mut Image) {
        let (w, h) = (self.intr.width as usize, self.intr.height as usize);
        let n = w * h;
        self.acc.resize(n, 0.0);
        self.acc.fill(self.cfg.background_dn as f32);
        if let Some(band) = self.cfg.horizon_band {
            let rows = (band.rows as usize).min(h);
            for v in &mut self.acc[..rows * w] {
                *v += band.brightness_dn as f32;
            }
        }

        for light in lights {
            let ok = light.pixel.iter().all(|v| v.is_finite())
                && light.velocity_px.iter().all(|v| v.is_finite())
                && light.range_m.is_finite()
                && light.range_m > 0.0
                && light.gain.is_finite()
                && light.gain >= 0.0;
            if !ok {
                self.rejected_lights += 1;
                continue;
            }
            let [rx, ry] = self.blob_radius_px(light.range_m);
            let sigma = [0.5 * rx, 0.5 * ry];
            let peak = self.peak_dn(light.range_m) * light.gain;
            let flux = peak * std::f64::consts::TAU * sigma[0] * sigma[1];
            let [vx, vy] = light.velocity_px;
            let speed = vx.hypot(vy);
            let len = match self.cfg.motion_blur_px {
                Some(max) if speed > 0.0 => speed.min(max),
                _ => 0.0,
            };
            if len > 0.0 {
                // Midpoint rule along the segment, spaced at most half a σ (and half a pixel).
                let spacing = (0.5 * sigma[0].min(sigma[1])).min(0.5);
                let samples = ((len / spacing).ceil() as usize).clamp(1, MAX_BLUR_SAMPLES);
                let (ux, uy) = (vx / speed * len, vy / speed * len);
                let f = flux / samples as f64;
                for k in 0..samples {
                    let s = (k as f64 + 0.5) / samples as f64 - 0.5;
                    let c = [light.pixel[0] + s * ux, light.pixel[1] + s * uy];
                    self.add_spot(c, sigma, f);
                }
            } else {
                self.add_spot(light.pixel, sigma, flux);
            }
        }

        self.last_glints = 0;
        if self.cfg.glint_specks > 0.0
            && n > 0
            && let Ok(poisson) = Poisson::new(self.cfg.glint_specks)
        {
            let count = poisson.sample(&mut self.rng) as usize;
            let s = self.cfg.glint_sigma_px;
            let flux = self.cfg.glint_brightness_dn * std::f64::consts::TAU * s * s;
            let (wm, hm) = (w as f64 - 1.0, h as f64 - 1.0);
            for _ in 0..count {
                let c = [self.rng.random::<f64>() * wm, self.rng.random::<f64>() * hm];
                self.add_spot(c, [s, s], flux);
            }
            self.last_glints = count;
        }

        out.width = self.intr.width;
        out.height = self.intr.height;
        out.data.resize(n, 0);
        let sigma = self.cfg.noise_sigma_dn;
        if sigma > 0.0 {
            for (o, &a) in out.data.iter_mut().zip(&self.acc) {
                let z: f64 = StandardNormal.sample(&mut self.rng);
                *o = quantise(a as f64 + sigma * z);
            }
        } else {
            for (o, &a) in out.data.iter_mut().zip(&self.acc) {
                *o = quantise(a as f64);
            }
        }
    }

    /// Adds a Gaussian spot of total `flux` (DN·px²) centred at `c` to the linear frame, each
    /// pixel getting the spot's integral over its square.
    fn add_spot(&mut self, c: [f64; 2], sigma: [f64; 2], flux: f64) {
        let (w, h) = (self.intr.width as usize, self.intr.height as usize);
        let Some((x0, x1)) = axis_weights(c[0], sigma[0], w, &mut self.wx) else {
            return;
        };
        let Some((y0, _)) = axis_weights(c[1], sigma[1], h, &mut self.wy) else {
            return;
        };
        for (j, &wy) in self.wy.iter().enumerate() {
            let row = (y0 + j) * w;
            let f = flux * wy;
            for (a, &wx) in self.acc[row + x0..=row + x1].iter_mut().zip(&self.wx) {
                *a += (f * wx) as f32;
            }
        }
    }
}

/// Fractions of a 1-D Gaussian (centre `c`, deviation `sigma`) falling in each pixel of an axis
/// of `n` pixels, into `weights`; returns the first and last pixel, `None` when the spot misses
/// the axis.
fn axis_weights(c: f64, sigma: f64, n: usize, weights: &mut Vec<f64>) -> Option<(usize, usize)> {
    weights.clear();
    let ext = SPOT_EXTENT_SIGMAS * sigma + 1.0;
    let (lo, hi) = ((c - ext).floor().max(0.0), (c + ext).ceil());
    if n == 0 || hi < 0.0 || lo > (n - 1) as f64 {
        return None;
    }
    let (i0, i1) = (lo as usize, (hi as usize).min(n - 1));
    let k = std::f64::consts::FRAC_1_SQRT_2 / sigma;
    let cdf = |u: f64| 0.5 * erfc(-(u - c) * k);
    let mut left = cdf(i0 as f64 - 0.5);
    for i in i0..=i1 {
        let right = cdf(i as f64 + 0.5);
        weights.push(right - left);
        left = right;
    }
    Some((i0, i1))
}

fn quantise(v: f64) -> u8 {
    // NaN maps to 0.
    v.clamp(0.0, 255.0).round() as u8
}

/// Complementary error function, fractional error below 1.2·10⁻⁷ everywhere (Chebyshev fit of
/// Numerical Recipes, `erfcc`).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let ans = t * (-z * z + poly).exp();
    if x >= 0.0 { ans } else { 2.0 - ans }
}

/// The noise-free view of each visible marker in a frame captured at the states' time (the
/// middle of an exposure of `exposure_s`): its distorted pixel and range from
/// [`GeometricCamera`]'s own projection ([`GeometricCamera::true_normalized`],
/// [`GeometricCamera::marker_in_camera`], [`Intrinsics::project_normalized`]), and its pixel
/// motion over the exposure by central difference of the same projection with the vehicle and
/// the deck moved `∓exposure_s/2` along their velocities and angular rates.
///
/// Visibility is the geometric camera's (in front, within range, above the deck plane, inside
/// the lens model's valid region); a light whose centre is just off the image is kept, since its
/// blob can still reach into it. At most [`MAX_DETECTIONS`] lights, in marker order.
pub fn light_views(
    camera: &GeometricCamera,
    vehicle: &VehicleState,
    deck: &DeckState,
    markers_deck: &[Vector3<f64>],
    gains: Option<&[f64]>,
    exposure_s: f64,
) -> ArrayVec<LightView, MAX_DETECTIONS> {
    let intr = camera.config().intrinsics;
    let half = if exposure_s.is_finite() && exposure_s > 0.0 {
        0.5 * exposure_s
    } else {
        0.0
    };
    let before = propagate(vehicle, deck, -half);
    let after = propagate(vehicle, deck, half);
    let pixel_at = |(v, d): &(VehicleState, DeckState), b: &Vector3<f64>| {
        let s = camera.marker_in_camera(v, d, b);
        (s.x > 1e-3).then(|| intr.project_normalized(s.y / s.x, s.z / s.x))
    };
    let mut views = ArrayVec::new();
    for (k, b) in markers_deck.iter().enumerate() {
        let gain = gains.and_then(|g| g.get(k)).copied().unwrap_or(1.0);
        let Some([x, y]) = camera.true_normalized(vehicle, deck, b) else {
            continue;
        };
        let pixel = intr.project_normalized(x, y);
        let range_m = camera.marker_in_camera(vehicle, deck, b).norm();
        let velocity_px = match (half > 0.0)
            .then(|| pixel_at(&before, b).zip(pixel_at(&after, b)))
            .flatten()
        {
            Some((p0, p1)) => [p1[0] - p0[0], p1[1] - p0[1]],
            None => [0.0, 0.0],
        };
        let view = LightView {
            pixel,
            range_m,
            velocity_px,
            gain,
        };
        if views.try_push(view).is_err() {
            break;
        }
    }
    views
}

/// The rendered camera of the simulator: the geometric camera's visibility and projection, its
/// dropouts and spurious lights, then a [`Renderer`] frame.
#[derive(Clone, Debug)]
pub struct RenderedCamera {
    renderer: Renderer,
    rng: ChaCha8Rng,
}

impl RenderedCamera {
    pub fn new(cfg: RenderConfig, intrinsics: Intrinsics, seed: u64) -> Self {
        RenderedCamera {
            renderer: Renderer::new(cfg, intrinsics, seed),
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_7e11),
        }
    }

    /// One image of the markers: each visible light is missed with the camera's
    /// `dropout_prob`; `spurious_per_frame` false lights (Poisson) appear at random pixels, as
    /// lights at the median range of the real ones; `edit` (sensor faults) then edits the lights'
    /// pixels as it edits a geometric frame.
    pub fn capture(
        &mut self,
        camera: &GeometricCamera,
        vehicle: &VehicleState,
        deck: &DeckState,
        markers_deck: &[Vector3<f64>],
        gains: Option<&[f64]>,
        edit: impl FnOnce(&mut PixelFrame),
    ) -> Image {
        let cfg = camera.config();
        let exposure_s = self.renderer.config().exposure_s;
        let mut views = light_views(camera, vehicle, deck, markers_deck, gains, exposure_s);
        if cfg.dropout_prob > 0.0 {
            views.retain(|_| !self.rng.random_bool(cfg.dropout_prob));
        }
        let mut ranges: ArrayVec<f64, MAX_DETECTIONS> = views.iter().map(|v| v.range_m).collect();
        ranges.sort_by(f64::total_cmp);
        let spurious_range = ranges.get(ranges.len() / 2).copied().unwrap_or(1.0);
        let intr = cfg.intrinsics;
        let (w, h) = (intr.width as f64 - 1.0, intr.height as f64 - 1.0);
        if cfg.spurious_per_frame > 0.0
            && let Ok(p) = Poisson::new(cfg.spurious_per_frame)
        {
            for _ in 0..p.sample(&mut self.rng) as usize {
                let pixel = [self.rng.random::<f64>() * w, self.rng.random::<f64>() * h];
                let spurious = LightView {
                    pixel,
                    range_m: spurious_range,
                    velocity_px: [0.0; 2],
                    gain: 1.0,
                };
                if views.try_push(spurious).is_err() {
                    break;
                }
            }
        }
        // Faults edit the lights through the same pixel-frame interface as geometric frames:
        // a point that matches a light keeps it, any other point is a spurious light.
        let mut px = PixelFrame {
            t_capture: deck.t,
            seq: 0,
            points: views.iter().map(|v| v.pixel).collect(),
        };
        edit(&mut px);
        let mut drawn = ArrayVec::<LightView, MAX_DETECTIONS>::new();
        for p in &px.points {
            let view = views
                .iter()
                .find(|v| v.pixel == *p)
                .copied()
                .unwrap_or(LightView {
                    pixel: *p,
                    range_m: spurious_range,
                    velocity_px: [0.0; 2],
                    gain: 1.0,
                });
            drawn.push(view);
        }
        let mut image = Image::default();
        self.renderer.render_into(&drawn, &mut image);
        image
    }
}

/// The vehicle and deck moved by `dt` at constant velocity (the deck with its acceleration) and
/// constant angular rate.
fn propagate(vehicle: &VehicleState, deck: &DeckState, dt: f64) -> (VehicleState, DeckState) {
    let v = VehicleState {
        position: vehicle.position + vehicle.velocity * dt,
        attitude: vehicle.attitude * UnitQuaternion::from_scaled_axis(vehicle.omega * dt),
        ..*vehicle
    };
    let d = DeckState {
        t: deck.t + dt,
        position: deck.position + deck.velocity * dt + deck.acceleration * (0.5 * dt * dt),
        r_id: deck.r_id * Rotation3::from_scaled_axis(deck.omega * dt).into_inner(),
        ..*deck
    };
    (v, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::CameraSimConfig;
    use crate::fixtures::{still_deck, table3_markers as markers};
    use deckland_flight::camera::MountConfig;

    fn intr(width: u32, height: u32) -> Intrinsics {
        Intrinsics {
            width,
            height,
            fx: 300.0,
            fy: 300.0,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            distortion: [0.0; 5],
        }
    }

    /// A dark, noise-free, clutter-free camera whose light at `RANGE` has blob radius `radius_px`
    /// and peak `peak_dn` above the background.
    const RANGE: f64 = 5.0;
    const BACKGROUND: f64 = 10.0;
    fn config(radius_px: f64, peak_dn: f64, noise: f64) -> RenderConfig {
        RenderConfig {
            light_intensity: peak_dn * RANGE * RANGE,
            exposure: 1.0,
            exposure_s: 0.005,
            light_radius_m: radius_px * RANGE / 300.0,
            min_blob_radius_px: 0.8,
            background_dn: BACKGROUND,
            noise_sigma_dn: noise,
            motion_blur_px: None,
            glint_specks: 0.0,
            glint_brightness_dn: 200.0,
            glint_sigma_px: 0.5,
            horizon_band: None,
        }
    }

    fn light(x: f64, y: f64) -> LightView {
        LightView {
            pixel: [x, y],
            range_m: RANGE,
            velocity_px: [0.0, 0.0],
            gain: 1.0,
        }
    }

    /// Intensity-weighted centroid of the pixels above `threshold`, weights `value − background`.
    fn centroid(img: &Image, background: f64, threshold: f64) -> Option<[f64; 2]> {
        let (mut sw, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in 0..img.height {
            for x in 0..img.width {
                let v = img.get(x, y).unwrap() as f64;
                if v > threshold {
                    let w = v - background;
                    sw += w;
                    sx += w * x as f64;
                    sy += w * y as f64;
                }
            }
        }
        (sw > 0.0).then(|| [sx / sw, sy / sw])
    }

    /// RMS spread of the image above the background along each axis, px (all pixels).
    fn spread(img: &Image, background: f64) -> [f64; 2] {
        let c = centroid(img, background, background).unwrap();
        let (mut sw, mut sxx, mut syy) = (0.0, 0.0, 0.0);
        for y in 0..img.height {
            for x in 0..img.width {
                let w = img.get(x, y).unwrap() as f64 - background;
                sw += w;
                sxx += w * (x as f64 - c[0]).powi(2);
                syy += w * (y as f64 - c[1]).powi(2);
            }
        }
        [(sxx / sw).sqrt(), (syy / sw).sqrt()]
    }

    /// Connected (8-neighbour) regions above `threshold`.
    fn blobs(img: &Image, threshold: u8) -> usize {
        let (w, h) = (img.width as i64, img.height as i64);
        let mut seen = vec![false; img.data.len()];
        let mut count = 0;
        let mut stack = Vec::new();
        for start in 0..img.data.len() {
            if seen[start] || img.data[start] <= threshold {
                continue;
            }
            count += 1;
            seen[start] = true;
            stack.push(start);
            while let Some(p) = stack.pop() {
                let (x, y) = ((p as i64) % w, (p as i64) / w);
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let (nx, ny) = (x + dx, y + dy);
                        if nx < 0 || ny < 0 || nx >= w || ny >= h {
                            continue;
                        }
                        let q = (ny * w + nx) as usize;
                        if !seen[q] && img.data[q] > threshold {
                            seen[q] = true;
                            stack.push(q);
                        }
                    }
                }
            }
        }
        count
    }

    #[test]
    fn erfc_matches_tabulated_values() {
        for (x, erf) in [
            (0.0, 0.0),
            (0.5, 0.520_499_877_813_046_5),
            (1.0, 0.842_700_792_949_714_9),
            (2.0, 0.995_322_265_018_952_7),
            (-1.5, -0.966_105_146_475_310_7),
        ] {
            assert!((1.0 - erfc(x) - erf).abs() < 2e-7, "erf({x})");
        }
        assert!((erfc(4.0) / 1.541_725_790_028_002e-8 - 1.0).abs() < 1.2e-7);
    }

    #[test]
    fn default_config_is_valid_and_round_trips() {
        let cfg = RenderConfig::default();
        cfg.validate().unwrap();
        let text = toml::to_string(&cfg).unwrap();
        let back: RenderConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, cfg);
        let partial: RenderConfig = toml::from_str(
            "glint_specks = 2.0\nhorizon_band = { rows = 30, brightness_dn = 90.0 }",
        )
        .unwrap();
        assert_eq!(partial.glint_specks, 2.0);
        assert_eq!(partial.horizon_band.unwrap().rows, 30);
        assert!(toml::from_str::<RenderConfig>("gain = 2.0").is_err());
        let bad = RenderConfig {
            noise_sigma_dn: -1.0,
            ..cfg
        };
        assert_eq!(bad.validate().unwrap_err().field, "render.noise_sigma_dn");
        let bad = RenderConfig {
            min_blob_radius_px: 0.0,
            ..cfg
        };
        assert!(bad.validate().is_err());
    }

    /// Noise-free, over a grid of sub-pixel offsets: the renderer's centroid (weights
    /// `value − background` over every pixel) is within 0.03 px of the centre at every blob size,
    /// down to the minimum (σ = 0.4 px, where averaging over pixels leaves ≈0.014 px per axis).
    ///
    /// The thresholded centroid (threshold background + 5·3 DN, ≈10 % of the 150 DN peak) adds
    /// the estimator's own truncation bias: the weights jump from 0 to ≈15 DN at the threshold,
    /// so which ring of pixels is cut depends on the offset. It is within 0.05 px from a radius
    /// of 4 px, and within 0.12 px below that (measured: 0.07 at 2 px, 0.11 at 1 px). Weighting
    /// by `value − threshold` instead removes the jump (measured ≤ 0.03 px from 1.5 px radius).
    #[test]
    fn noise_free_centroid_is_sub_pixel_accurate() {
        let threshold = BACKGROUND + 5.0 * 3.0;
        let offsets = [0.0, 0.25, 0.5, 0.73];
        for radius in [0.8, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0] {
            let mut r = Renderer::new(config(radius, 150.0, 0.0), intr(64, 48), 1);
            let (mut worst_full, mut worst_thresholded) = (0.0f64, 0.0f64);
            for ox in offsets {
                for oy in offsets {
                    let (x, y) = (30.0 + ox, 22.0 + oy);
                    let img = r.render(&[light(x, y)]);
                    let error = |c: [f64; 2]| (c[0] - x).hypot(c[1] - y);
                    let full = error(centroid(img, BACKGROUND, BACKGROUND).unwrap());
                    let thresholded = error(centroid(img, BACKGROUND, threshold).unwrap());
                    worst_full = worst_full.max(full);
                    worst_thresholded = worst_thresholded.max(thresholded);
                }
            }
            eprintln!(
                "noise-free, blob radius {radius} px: worst centroid error {worst_full:.4} px, \
                 thresholded {worst_thresholded:.4} px"
            );
            assert!(worst_full < 0.03, "radius {radius}: {worst_full}");
            let bound = if radius >= 4.0 { 0.05 } else { 0.12 };
            assert!(
                worst_thresholded < bound,
                "radius {radius}: {worst_thresholded}"
            );
        }
    }

    /// Noisy: peak 150 DN above background, σ = 3 DN: RMS error below 0.2 px over 50 frames.
    #[test]
    fn noisy_centroid_within_a_fifth_of_a_pixel_rms() {
        let threshold = BACKGROUND + 5.0 * 3.0;
        for radius in [0.8, 1.5, 2.0, 4.0] {
            let mut r = Renderer::new(config(radius, 150.0, 3.0), intr(64, 48), 7);
            let mut offsets = ChaCha8Rng::seed_from_u64(99);
            let mut sum2 = 0.0;
            for _ in 0..50 {
                let x = 30.0 + offsets.random::<f64>();
                let y = 22.0 + offsets.random::<f64>();
                let img = r.render(&[light(x, y)]);
                let c = centroid(img, BACKGROUND, threshold).unwrap();
                sum2 += (c[0] - x).powi(2) + (c[1] - y).powi(2);
            }
            let rms = (sum2 / 50.0).sqrt();
            eprintln!("noisy centroid, blob radius {radius} px: RMS error {rms:.4} px");
            assert!(rms < 0.2, "radius {radius}: RMS {rms}");
        }
    }

    #[test]
    fn close_light_saturates() {
        let mut cfg = config(2.0, 150.0, 3.0);
        cfg.light_radius_m = 0.01;
        let mut r = Renderer::new(cfg, intr(64, 48), 3);
        assert!(r.peak_dn(0.5) > 255.0 * 10.0);
        let img = r.render(&[LightView {
            range_m: 0.5,
            ..light(31.3, 23.6)
        }]);
        let saturated = img.data.iter().filter(|&&v| v == 255).count();
        assert!(saturated > 5, "{saturated} saturated pixels");
        assert_eq!(img.get(31, 24), Some(255));
        // The saturated blob is still centred.
        let c = centroid(img, BACKGROUND, BACKGROUND + 15.0).unwrap();
        assert!(
            (c[0] - 31.3).abs() < 0.1 && (c[1] - 23.6).abs() < 0.1,
            "{c:?}"
        );
    }

    #[test]
    fn blob_radius_shrinks_with_range_down_to_the_minimum() {
        let cfg = RenderConfig {
            light_intensity: 1000.0,
            light_radius_m: 0.04,
            noise_sigma_dn: 0.0,
            background_dn: 0.0,
            ..RenderConfig::default()
        };
        let mut r = Renderer::new(cfg, intr(96, 96), 0);
        let mut last = f64::INFINITY;
        for range in [2.0, 4.0, 8.0] {
            // Keep the peak at 200 DN so that quantisation does not distort the spread.
            r.cfg.exposure *= 200.0 / r.peak_dn(range);
            let [rx, ry] = r.blob_radius_px(range);
            assert!((rx - 300.0 * 0.04 / range).abs() < 1e-12 && rx == ry);
            let s = spread(
                r.render(&[LightView {
                    range_m: range,
                    ..light(47.3, 48.1)
                }]),
                0.0,
            );
            // A Gaussian of σ = r/2 averaged over pixels: variance σ² + 1/12.
            let expect = (0.25 * rx * rx + 1.0 / 12.0).sqrt();
            eprintln!("range {range} m: blob radius {rx} px, spread {s:?}, expected {expect:.3}");
            assert!((s[0] / expect - 1.0).abs() < 0.02, "{s:?} vs {expect}");
            assert!((s[1] / expect - 1.0).abs() < 0.02, "{s:?} vs {expect}");
            assert!(s[0] < last);
            last = s[0];
        }
        assert_eq!(r.blob_radius_px(20.0), [0.8, 0.8]);
        assert_eq!(r.blob_radius_px(40.0), [0.8, 0.8]);
        assert!((r.peak_dn(4.0) / r.peak_dn(8.0) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn motion_blur_smears_along_the_velocity_and_keeps_the_centre() {
        let mut cfg = config(2.0, 150.0, 0.0);
        let still = spread(
            Renderer::new(cfg, intr(80, 48), 0).render(&[light(40.2, 22.6)]),
            BACKGROUND,
        );
        // Without blur configured the velocity is ignored.
        let moving = LightView {
            velocity_px: [6.0, 0.0],
            ..light(40.2, 22.6)
        };
        let unblurred = Renderer::new(cfg, intr(80, 48), 0)
            .render(&[moving])
            .clone();
        assert_eq!(
            unblurred,
            *Renderer::new(cfg, intr(80, 48), 0).render(&[light(40.2, 22.6)])
        );
        cfg.motion_blur_px = Some(10.0);
        for (v, len) in [([6.0, 0.0], 6.0), ([30.0, 0.0], 10.0)] {
            let mut r = Renderer::new(cfg, intr(80, 48), 0);
            let img = r.render(&[LightView {
                velocity_px: v,
                ..moving
            }]);
            let s = spread(img, BACKGROUND);
            // A uniform segment of length l adds l²/12 to the variance along it.
            let expect = (still[0].powi(2) + len * len / 12.0).sqrt();
            assert!((s[0] / expect - 1.0).abs() < 0.05, "{s:?} vs {expect}");
            assert!((s[1] / still[1] - 1.0).abs() < 0.05, "{s:?} vs {still:?}");
            let c = centroid(img, BACKGROUND, BACKGROUND + 1.0).unwrap();
            assert!(
                (c[0] - 40.2).abs() < 0.05 && (c[1] - 22.6).abs() < 0.05,
                "{c:?}"
            );
        }
        // A diagonal blur spreads both axes equally.
        let mut r = Renderer::new(cfg, intr(80, 48), 0);
        let s = spread(
            r.render(&[LightView {
                velocity_px: [4.0, 4.0],
                ..moving
            }]),
            BACKGROUND,
        );
        assert!((s[0] / s[1] - 1.0).abs() < 0.02, "{s:?}");
    }

    #[test]
    fn glint_specks_appear_with_the_configured_mean() {
        let cfg = RenderConfig {
            noise_sigma_dn: 0.0,
            glint_specks: 3.0,
            ..config(2.0, 150.0, 0.0)
        };
        let mut r = Renderer::new(cfg, intr(320, 240), 5);
        let frames = 1000;
        let (mut seen, mut drawn) = (0, 0);
        for _ in 0..frames {
            let img = r.render(&[]);
            seen += blobs(img, (BACKGROUND + 50.0) as u8);
            drawn += r.last_glints();
        }
        let mean = seen as f64 / frames as f64;
        eprintln!("glint specks: mean {mean} per frame seen, {drawn} drawn");
        // Standard error of the mean √(3/1000) ≈ 0.055.
        assert!((mean - 3.0).abs() < 0.2, "mean {mean}");
        assert!(seen <= drawn && drawn - seen < 10, "{seen} seen of {drawn}");
        let quiet = RenderConfig {
            glint_specks: 0.0,
            ..cfg
        };
        let mut r = Renderer::new(quiet, intr(320, 240), 5);
        assert_eq!(blobs(r.render(&[]), (BACKGROUND + 50.0) as u8), 0);
    }

    #[test]
    fn horizon_band_brightens_the_top_rows() {
        let cfg = RenderConfig {
            horizon_band: Some(HorizonBand {
                rows: 12,
                brightness_dn: 90.0,
            }),
            ..config(2.0, 150.0, 0.0)
        };
        let mut r = Renderer::new(cfg, intr(64, 48), 0);
        let img = r.render(&[]);
        assert_eq!(img.get(5, 0), Some(100));
        assert_eq!(img.get(63, 11), Some(100));
        assert_eq!(img.get(0, 12), Some(10));
        // A band taller than the image covers it and does not panic.
        let tall = RenderConfig {
            horizon_band: Some(HorizonBand {
                rows: 1000,
                brightness_dn: 90.0,
            }),
            ..cfg
        };
        let img = Renderer::new(tall, intr(64, 48), 0).render(&[]).clone();
        assert!(img.data.iter().all(|&v| v == 100));
    }

    #[test]
    fn same_seed_same_frames() {
        let cfg = RenderConfig {
            glint_specks: 2.0,
            motion_blur_px: Some(8.0),
            ..config(2.0, 150.0, 3.0)
        };
        let lights = [
            light(20.3, 11.9),
            LightView {
                velocity_px: [3.0, -1.0],
                ..light(44.6, 30.2)
            },
        ];
        let mut a = Renderer::new(cfg, intr(64, 48), 11);
        let mut b = Renderer::new(cfg, intr(64, 48), 11);
        let mut c = Renderer::new(cfg, intr(64, 48), 12);
        for _ in 0..5 {
            let ia = a.render(&lights).clone();
            assert_eq!(&ia, b.render(&lights));
            assert_ne!(&ia, c.render(&lights));
        }
    }

    #[test]
    fn buffers_are_reused() {
        let cfg = RenderConfig {
            glint_specks: 2.0,
            motion_blur_px: Some(8.0),
            ..config(2.0, 150.0, 3.0)
        };
        let mut r = Renderer::new(cfg, intr(64, 48), 0);
        let lights = [LightView {
            velocity_px: [3.0, -1.0],
            range_m: 0.05,
            ..light(20.0, 20.0)
        }];
        let ptr = r.render(&lights).data.as_ptr();
        let (acc, wx, wy) = (r.acc.as_ptr(), r.wx.as_ptr(), r.wy.as_ptr());
        for _ in 0..3 {
            assert_eq!(r.render(&lights).data.as_ptr(), ptr);
        }
        assert_eq!(
            (r.acc.as_ptr(), r.wx.as_ptr(), r.wy.as_ptr()),
            (acc, wx, wy)
        );
        // A caller's buffer is resized once, then reused.
        let mut out = Image::default();
        r.render_into(&lights, &mut out);
        let ptr = out.data.as_ptr();
        r.render_into(&lights, &mut out);
        assert_eq!((out.data.as_ptr(), out.width, out.height), (ptr, 64, 48));
    }

    #[test]
    fn lights_off_the_image_or_invalid_do_not_panic() {
        let mut r = Renderer::new(config(2.0, 150.0, 0.0), intr(64, 48), 0);
        let lights = [
            light(-50.0, -50.0),
            light(1e6, 3.0),
            light(3.0, -1e12),
            LightView {
                velocity_px: [1e9, 1e9],
                ..light(-1e6, 20.0)
            },
        ];
        let img = r.render(&lights);
        assert!(img.data.iter().all(|&v| v == 10));
        let invalid = [
            light(f64::NAN, 3.0),
            LightView {
                range_m: 0.0,
                ..light(10.0, 10.0)
            },
            LightView {
                range_m: -1.0,
                ..light(10.0, 10.0)
            },
            LightView {
                velocity_px: [f64::INFINITY, 0.0],
                ..light(10.0, 10.0)
            },
        ];
        assert!(r.render(&invalid).data.iter().all(|&v| v == 10));
        assert_eq!(r.rejected_lights(), 4);
        // Straddling the corner: partly drawn.
        let img = r.render(&[light(-0.4, 47.2)]);
        assert!(img.get(0, 47).unwrap() > 50);
        // An empty image.
        let mut empty = Renderer::new(
            RenderConfig {
                glint_specks: 3.0,
                ..RenderConfig::default()
            },
            intr(0, 0),
            0,
        );
        assert!(empty.render(&[light(0.0, 0.0)]).data.is_empty());
    }

    #[test]
    fn pgm_header_and_payload() {
        let mut r = Renderer::new(config(2.0, 150.0, 0.0), intr(64, 48), 0);
        let img = r.render(&[light(12.0, 30.0)]);
        let pgm = img.to_pgm();
        let header = b"P5\n64 48\n255\n";
        assert_eq!(&pgm[..header.len()], header);
        assert_eq!(pgm.len(), header.len() + 64 * 48);
        assert_eq!(&pgm[header.len()..], &img.data[..]);
        assert_eq!(img.get(12, 30), Some(pgm[header.len() + 30 * 64 + 12]));
        assert_eq!(img.get(64, 0), None);
        assert_eq!(img.get(0, 48), None);
    }

    fn camera(distortion: [f64; 5]) -> GeometricCamera {
        GeometricCamera::new(
            CameraSimConfig {
                rate_hz: 30.0,
                latency_s: 0.0,
                pixel_noise: 0.0,
                intrinsics: Intrinsics {
                    distortion,
                    ..intr(752, 480)
                },
                mount: MountConfig {
                    position: [0.05, 0.0, 0.08],
                    tilt_deg: [0.0; 3],
                },
                max_range: 30.0,
                spurious_per_frame: 0.0,
                dropout_prob: 0.0,
                frame_drop_prob: 0.0,
            },
            0,
        )
    }

    /// The views are the geometric camera's own noise-free pixels; the velocity of a light seen
    /// straight down from a vehicle flying north is `fy·v·T/h` down the image.
    #[test]
    fn light_views_reuse_the_geometric_projection() {
        let cam = camera([-0.28, 0.09, 0.001, -0.0005, -0.012]);
        let deck = still_deck();
        let vehicle = VehicleState::at_rest(Vector3::new(0.1, -0.05, -1.5), 0.3);
        let views = light_views(&cam, &vehicle, &deck, &markers(), None, 0.01);
        assert_eq!(views.len(), 4);
        for (v, b) in views.iter().zip(markers()) {
            assert_eq!(Some(v.pixel), cam.true_pixel(&vehicle, &deck, &b));
            let range = (deck.point_position(&b)
                - (vehicle.position + vehicle.attitude * Vector3::new(0.05, 0.0, 0.08)))
            .norm();
            assert!((v.range_m - range).abs() < 1e-12);
            assert_eq!(v.velocity_px, [0.0, 0.0]);
        }

        let cam = camera([0.0; 5]);
        let b = Vector3::new(0.3, -0.2, 0.0);
        let h = 2.0;
        let moving = VehicleState {
            velocity: Vector3::new(1.0, 0.0, 0.0),
            ..VehicleState::at_rest(
                b - Vector3::new(0.05, 0.0, 0.08) + Vector3::new(0.0, 0.0, -2.0),
                0.0,
            )
        };
        let views = light_views(&cam, &moving, &deck, &[b], None, 0.01);
        let v = views[0];
        assert!((v.pixel[0] - 375.5).abs() < 1e-9 && (v.pixel[1] - 239.5).abs() < 1e-9);
        assert!(v.velocity_px[0].abs() < 1e-9, "{:?}", v.velocity_px);
        assert!(
            (v.velocity_px[1] - 300.0 * 0.01 / h).abs() < 1e-9,
            "{:?}",
            v.velocity_px
        );
        // A yawing vehicle turns the image about the principal point: a light ahead of the
        // camera centre moves sideways.
        let yawing = VehicleState {
            omega: Vector3::new(0.0, 0.0, 1.0),
            ..VehicleState::at_rest(Vector3::new(-0.5, 0.0, -2.0), 0.0)
        };
        let v = light_views(&cam, &yawing, &deck, &[Vector3::zeros()], None, 0.01)[0];
        assert!(
            v.velocity_px[0].abs() > 0.5 && v.velocity_px[1].abs() < 0.05,
            "{v:?}"
        );
        // Invisible markers are left out; no exposure, no motion.
        let far = VehicleState::at_rest(Vector3::new(0.0, 0.0, -40.0), 0.0);
        assert!(light_views(&cam, &far, &deck, &markers(), None, 0.01).is_empty());
        let v = light_views(&cam, &moving, &deck, &[b], None, 0.0)[0];
        assert_eq!(v.velocity_px, [0.0, 0.0]);
    }

    /// End to end: rendered from the geometric views, the thresholded centroids land on the
    /// geometric camera's pixels.
    #[test]
    fn rendered_views_centroid_on_the_geometric_pixels() {
        let cam = camera([-0.28, 0.09, 0.001, -0.0005, -0.012]);
        let deck = still_deck();
        let vehicle = VehicleState::at_rest(Vector3::new(0.4, 0.2, -2.5), 0.3);
        let views = light_views(&cam, &vehicle, &deck, &markers(), None, 0.01);
        // Unsaturated (≈150 DN peak) blobs of about 3 px radius at the lights' ≈2.5 m.
        let cfg = RenderConfig {
            noise_sigma_dn: 0.0,
            light_intensity: 150.0 * 2.5 * 2.5,
            light_radius_m: 0.025,
            ..RenderConfig::default()
        };
        let mut r = Renderer::new(cfg, cam.config().intrinsics, 0);
        for v in &views {
            let img = r.render(std::slice::from_ref(v));
            let c = centroid(img, cfg.background_dn, cfg.background_dn).unwrap();
            let err = (c[0] - v.pixel[0]).hypot(c[1] - v.pixel[1]);
            eprintln!(
                "end to end: centroid error {err:.4} px at range {:.2} m",
                v.range_m
            );
            assert!(err < 0.03, "{c:?} vs {:?}", v.pixel);
        }
    }
}
