//! Every tracker parameter, its default and its meaning, in one place.
//!
//! A run takes these defaults, then the config's `[tracker]` table, then each marker's own
//! `[marker.tracker]` table (the app's config module builds its override tables from the
//! same list, [`marker_params!`], so a parameter is declared once and the tracker knows
//! nothing of file formats). Distances in pixels are converted to the tracker's Q8 fixed
//! point (1/256 px) once, when the tracker is built.

macro_rules! define_params {
    ($( $(#[doc = $doc:literal])* $name:ident : $ty:ty = $default:expr, check $check:expr ;)*) => {
        /// Parameters of one marker's tracker. See each field for its default.
        #[derive(Clone, Copy, Debug, PartialEq)]
        pub struct MarkerParams {
            $( $(#[doc = $doc])* pub $name: $ty, )*
        }

        impl Default for MarkerParams {
            fn default() -> Self {
                MarkerParams { $( $name: $default, )* }
            }
        }

        impl MarkerParams {
            /// Checks every field's range; the error names the field.
            pub fn validate(&self) -> Result<(), String> {
                $(
                    {
                        let v = self.$name;
                        #[allow(clippy::redundant_closure_call)]
                        if let Err(why) = ($check)(v) {
                            return Err(format!("{}: {:?} {}", stringify!($name), v, why));
                        }
                    }
                )*
                Ok(())
            }
        }
    };
}

fn range_f(lo: f64, hi: f64) -> impl Fn(f64) -> Result<(), String> {
    move |v: f64| {
        if v.is_finite() && v >= lo && v <= hi {
            Ok(())
        } else {
            Err(format!("is not in {lo}..={hi}"))
        }
    }
}

fn range_u(lo: u32, hi: u32) -> impl Fn(u32) -> Result<(), String> {
    move |v: u32| {
        if v >= lo && v <= hi {
            Ok(())
        } else {
            Err(format!("is not in {lo}..={hi}"))
        }
    }
}

fn any(_: bool) -> Result<(), String> {
    Ok(())
}

impl MarkerParams {
    /// The colour model of `rgb` with these parameters' distance weights and σ.
    pub fn color_model(&self, rgb: [u8; 3]) -> crate::color::ColorModel {
        crate::color::ColorModel::new(
            rgb,
            crate::color::Weights {
                hue: self.weight_hue,
                saturation: self.weight_saturation,
                value: self.weight_value,
                chroma: self.weight_chroma,
                luma: self.weight_luma,
            },
            self.sigma,
        )
    }
}

/// Most particles one marker may have in one camera.
pub const MAX_PARTICLES: u32 = 4096;

/// Calls `$callback! { ... }` with every parameter as
/// `/// docs  name: type = default, check validator;` (one list for the tracker's
/// [`MarkerParams`] and the config's override tables).
#[macro_export]
#[doc(hidden)]
macro_rules! marker_params {
    ($callback:ident) => {
        $callback! {
        /// Particles per marker per camera. Default 128.
        ///
        /// Measured on the rendered scenes (tests/tracking.rs): the refined position's error is
        /// the same from 64 to 256 particles (0.153 px median on the clean T-pose) and the
        /// swing, cross and occlusion cases hold at all three; the particles' own centroid is
        /// 0.51 px at 256, 0.71 at 128, 1.0 at 64. 128 halves the cost of 256.
        particles: u32 = 128, check range_u(8, MAX_PARTICLES);
        /// σ of the likelihood `exp(-d²/2σ²)`, in colour-distance units (see `color`). Default 24.
        sigma: u32 = 24, check range_u(1, 1000);
        /// Standard deviation of the position noise added at each prediction, px, for a marker
        /// seen `noise_radius_px` or larger (see there). Default 3.0.
        position_noise_px: f64 = 3.0, check range_f(0.0, 100.0);
        /// Standard deviation of the velocity noise added at each prediction, px/frame, for a
        /// marker seen `noise_radius_px` or larger. Default 3.0.
        ///
        /// Measured on the rendered `arms` scene (hands up to ~20 px/frame): 1.0 loses the hands
        /// 139 times in 140 frames (each one a recovery scan), 2.0 18 times, 3.0 never.
        velocity_noise_px: f64 = 3.0, check range_f(0.0, 100.0);
        /// The marker radius (px) the two noises are set for; 0 (the default) leaves them
        /// unscaled. A marker smaller in the image (its unhidden radius: the largest measured
        /// lately) gets both noises scaled down by radius / this (down to a quarter), so a
        /// ball and its motion half as large in the image (a camera with half the resolution,
        /// a person twice as far) meet the same noise in units of the ball: the same share of
        /// particles lands on it. Not while a same-colour marker is within two radii + 2 px:
        /// there the colours cannot tell the balls apart, and the configured noise loses a
        /// ball sliding behind its sibling, so that recovery decides whose ball is whose when
        /// they part. 7.0 is the ball at 640x480 in the rendered scenes, where the noises
        /// were measured.
        ///
        /// Why: at 320x240 (ball radius ~3.2 px) the unscaled 3 px noises throw most particles
        /// off the ball (23 % land on it, 38 % at 640x480), so the filter's own loss test
        /// fires on 7 % of the views (`room`, seed 1): each a recovery scan and a velocity
        /// reset. Measured with 7.0 (the scratch scorer, seeds 1-6 of `crossing` and `dance`,
        /// with `assoc::parted`): at 320x240 identity swaps 3 against 10 unscaled, wrong runs
        /// over 2 frames 5 against 8, mean lost 0.87 % against 1.23 %, recoveries 4-5x fewer;
        /// at 640x480 swaps 3 against 0 and lost 0.83 % against 0.72 %. 5.0 leaves 640x480
        /// as it is but helps 320x240 less (6 swaps). So it is not on by default; the 320x240
        /// board configs set 7.0. Without the same-colour exception (or scaled by this
        /// frame's radius, which shrinks as a ball is hidden) it swapped far more: the filter
        /// clung to a hidden ball's last sliver and then to the sibling in front of it.
        noise_radius_px: f64 = 0.0, check range_f(0.0, 1000.0);
        /// A particle whose likelihood is below this fraction of the peak counts as "low". Default 0.05.
        low_likelihood: f64 = 0.05, check range_f(0.0, 1.0);
        /// The marker is lost when this fraction of its particles are low. Default 0.9.
        lost_fraction: f64 = 0.9, check range_f(0.0, 1.0);
        /// Recovery (paper 2.2): re-find a lost marker's colour region and respawn. Default true.
        recovery: bool = true, check any;
        /// Same-colour restriction (paper 2.3). Default true.
        same_color_restriction: bool = true, check any;
        /// Refine the particles' centroid with the colour centroid of nearby pixels. Default true.
        refine: bool = true, check any;
        /// A pixel belongs to the marker's colour region when its distance is below this many σ. Default 2.5.
        region_sigmas: f64 = 2.5, check range_f(0.1, 20.0);
        /// Smallest colour region (pixels) that initialisation or recovery accepts. Default 6.
        min_region_px: u32 = 6, check range_u(1, 1_000_000);
        /// Colour following (see `track::follow`): while the marker is tracked in 3D, its reference
        /// colour in each camera follows the change of the ball's colour, at most this many σ from
        /// the set colour; reset to the set colour after it is unconfirmed for
        /// `color_follow_frames`. 0 turns it off. Default 0 (off).
        ///
        /// Measured at 320x240 (the `lamp` preset, the right camera's white balance 32 % cooler
        /// after 4 s): lost 8.9 % off, 4.5 % at 1.0 (0.0 % before main c734a4a). On `dance` it cost lost 1.45 -> 2.58 % and
        /// 2 swaps, so it is not on by default yet.
        color_follow_sigmas: f64 = 0.0, check range_f(0.0, 2.0);
        /// Time constant of colour following, frames (each trusted frame moves the reference
        /// 1/this of the way to the ball's colour). Default 30 (1 s at 30 fps).
        color_follow_frames: u32 = 30, check range_u(1, 100_000);
        /// Weight of the circular hue difference in d² (sixteenths). Default 48.
        weight_hue: u32 = 48, check range_u(0, 256);
        /// Weight of the HSV saturation difference in d² (sixteenths). Default 8.
        weight_saturation: u32 = 8, check range_u(0, 256);
        /// Weight of the HSV value difference in d² (sixteenths). Default 1.
        weight_value: u32 = 1, check range_u(0, 256);
        /// Weight of the YCrCb chroma (Cb, Cr) difference in d² (sixteenths). Default 4.
        weight_chroma: u32 = 4, check range_u(0, 256);
        /// Weight of the YCrCb luma difference in d² (sixteenths). Default 0.
        weight_luma: u32 = 0, check range_u(0, 256);
            }
    };
}
pub use marker_params;

marker_params!(define_params);
